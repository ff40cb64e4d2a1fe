# Vehicle / driver state from drive_cycle_node.
std_msgs/Header header
uint64 step
float64 time_s                  # cycle time [s]
float64 target_speed_kmh        # cycle trace [km/h]
float64 vehicle_speed_kmh       # actual [km/h]
float64 distance_m              # driven distance [m]
int32 gear                      # 0 = neutral
bool clutch_closed
float64 brake_force_n           # service brake force [N]
float64 throttle_deg            # driver throttle demand [deg]
uint64 band_violations          # samples outside the +-2 km/h band so far
bool cycle_finished
