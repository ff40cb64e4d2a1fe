# Exhaust oxygen (UEGO) sensor reading: delayed by Eq 3.49 and saturated to 0.8..1.3.
std_msgs/Header header
uint64 step
float64 lambda_value         # normalised air/fuel ratio [-]
float64 afr                  # lambda_value * stoichiometric AFR [-]
bool saturated               # true when the reading is clipped at 0.8 or 1.3
