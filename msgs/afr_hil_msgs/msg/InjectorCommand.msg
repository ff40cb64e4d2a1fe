# Injected fuel mass flow command (thesis 4.5.1: the controller output is the injected fuel flow).
std_msgs/Header header
uint64 step                  # plant step this command answers (lockstep)
float64 fuel_mass_flow_g_s   # injected fuel mass flow, all cylinders [g/s]
string controller_name       # the kind: e.g. "pid", "fuzzy_pid", "nn", "stoich_ff"
string source_node           # fully qualified name of the sending node ("/pid_ctrl"): the plant applies commands
                             # only from the node granted the injector (ARCHITECTURE.md "Injector arbiter")
bool release                 # the sender's last command: it hands the injector over after this step
