# Dyno / vehicle load command from the input node to the plant.
uint8 MODE_TORQUE=0          # constant (or scripted) load torque on the crankshaft
uint8 MODE_SPEED=1           # speed held by the dyno; brake torque is the output
uint8 MODE_VEHICLE=2         # load torque and reflected inertia from the vehicle model
std_msgs/Header header
uint64 step
uint8 mode
float64 load_torque_nm       # load torque on the crankshaft [N m] (torque and vehicle modes)
float64 speed_rpm            # held engine speed [rpm] (speed mode)
float64 extra_inertia_kg_m2  # driveline+vehicle inertia reflected to the crankshaft [kg m^2] (vehicle mode, clutch closed)
bool clutch_closed           # vehicle mode: false = engine runs free (idle / gear change)
