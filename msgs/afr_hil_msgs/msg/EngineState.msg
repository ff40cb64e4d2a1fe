# Full test-bed record of the plant at step `step` (what a dyno cell logs; controllers must not use it).
uint32 FLAG_IDLE_FLOOR=1        # idle-speed governor holds the floor
uint32 FLAG_FUEL_CUT=2          # overrun fuel cut-off active
uint32 FLAG_REV_LIMIT=4         # rev limiter cutting fuel
uint32 FLAG_STALL=8             # engine stalled (speed at zero)
uint32 FLAG_WATCHDOG=16         # no injector command: plant runs open-loop stoichiometric fallback
uint32 FLAG_CHOKED=32           # throttle flow choked
uint32 FLAG_INPUT_CLAMPED=64    # an input was out of range and clamped this step
std_msgs/Header header
uint64 step
float64 time_s                    # simulated time [s]
float64 engine_speed_rpm          # [rpm]
float64 manifold_pressure_kpa     # [kPa]
float64 throttle_deg              # applied throttle angle [deg]
float64 throttle_air_flow_g_s     # air through throttle + idle bypass [g/s]
float64 port_air_flow_g_s         # air into the cylinders [g/s]
float64 injected_fuel_g_s         # fuel injected [g/s]
float64 cylinder_fuel_g_s         # fuel entering the cylinders [g/s]
float64 fuel_film_mass_g          # wall-film fuel mass [g]
float64 air_charge_g              # air charge per cylinder per cycle [g]
float64 brake_torque_nm           # [N m]
float64 indicated_torque_nm       # [N m]
float64 friction_torque_nm        # friction + pumping [N m]
float64 load_torque_nm            # load applied by dyno/vehicle [N m]
float64 spark_advance_deg         # [deg BTDC]
float64 lambda_cylinder           # in-cylinder lambda (undelayed) [-]
float64 afr_cylinder              # in-cylinder AFR [-]
float64 lambda_sensor             # delayed sensor reading [-]
float64 fuel_command_g_s          # last commanded fuel before special-operation logic [g/s]
string fuel_source                # controller name, or "watchdog"
uint32 flags                      # FLAG_* bitmask
