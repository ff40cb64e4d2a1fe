# Three-way catalyst conversion efficiencies (thesis appendix D lookup tables).
std_msgs/Header header
uint64 step
float64 afr                     # exhaust AFR the efficiencies are looked up at [-]
float64 nox_efficiency_pct      # instantaneous [%]
float64 hc_efficiency_pct
float64 co_efficiency_pct
float64 nox_mean_pct            # whole-run running mean [%]
float64 hc_mean_pct
float64 co_mean_pct
uint64 samples                  # samples in the running mean
