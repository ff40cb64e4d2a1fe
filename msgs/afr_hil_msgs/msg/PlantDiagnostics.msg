# Plant health: rejected/clamped inputs and loop timing (real-time mode).
std_msgs/Header header
uint64 step
string mode                         # "lockstep" or "realtime"
uint64 rejected_inputs              # NaN/inf/malformed messages dropped
uint64 clamped_inputs               # out-of-range values clamped
uint64 watchdog_activations         # times the injector watchdog took over
uint64 missed_deadlines             # realtime: periods whose step finished late
float64 loop_time_p50_ms            # realtime: step compute time percentiles [ms]
float64 loop_time_p99_ms
float64 loop_time_max_ms
float64 period_jitter_p99_ms        # realtime: |actual - nominal period| p99 [ms]
