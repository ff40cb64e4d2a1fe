# Throttle plate command from the input node (drive_cycle_node) to the plant.
# In lockstep mode `step` is the plant step this command applies to.
std_msgs/Header header
uint64 step
float64 throttle_deg        # throttle plate angle from closed [deg], plant clamps to 0..90
