# Published by every afr_controller_node (active or standby), latched (transient local).
std_msgs/Header header
string node_name
string controller            # pid | fuzzy_pid | nn
bool active                  # true: this node drives the injector
uint64 last_step             # last plant step handled
float64 last_command_g_s     # last command computed (applied or tracked) [g/s]
