# Injected fuel mass flow command (thesis 4.5.1: the controller output is the injected fuel flow).
std_msgs/Header header
uint64 step                  # plant step this command answers (lockstep)
float64 fuel_mass_flow_g_s   # injected fuel mass flow, all cylinders [g/s]
string controller_name       # e.g. "pid", "fuzzy_pid", "nn", "stoich_ff"
