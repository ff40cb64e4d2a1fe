# What a production ECU sees (sensor level only). Published by the plant (or a real ECU bridge).
std_msgs/Header header
uint64 step
float64 dt_s                     # control period this step spans [s]
float64 engine_speed_rpm         # crank sensor [rpm]
float64 manifold_pressure_kpa    # MAP sensor [kPa]
float64 manifold_temperature_k   # IAT sensor [K]
float64 mass_air_flow_g_s        # MAF sensor (throttle air flow) [g/s]
float64 throttle_deg             # throttle position sensor [deg]
float64 lambda_sensor            # exhaust lambda sensor, delayed, saturated 0.8..1.3 [-]
