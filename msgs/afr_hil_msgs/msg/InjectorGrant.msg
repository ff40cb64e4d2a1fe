# Who owns /plant/injector_cmd: published by the plant (latched) whenever the grant or its stray count changes.
uint8 REASON_CLAIM=0           # no owner: the first command of an eligible node claimed the injector
uint8 REASON_RELEASE=1         # the owner released it (hand-over): its last command, or its status said inactive
uint8 REASON_SILENT=2          # the owner sent nothing for watchdog_steps steps: the watchdog's fallback fuel applies
uint8 REASON_GONE=3            # the owner left the ROS graph
uint8 REASON_PREEMPT=4         # a node that reports itself active took it from an unannounced publisher
uint8 REASON_STRAY=5           # the grant is unchanged; a stray command was ignored (rate-limited update)
std_msgs/Header header
string owner                   # source_node of the granted node; "" = none (the watchdog's fallback fuel applies)
uint64 since_step              # first plant step the owner's commands apply to (owner "": first step without one)
string previous_owner          # "" = none
uint8 reason                   # REASON_*
uint64 stray_commands          # commands ignored so far, all sources
string[] stray_sources         # sources whose commands were ignored ("" = a publisher without source_node)
uint64[] stray_counts          # ignored commands per source, same order
