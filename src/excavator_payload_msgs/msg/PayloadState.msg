# The live load for an operator's display, on /excavator/payload/state at 10-20 Hz.
uint8 PHASE_EMPTY=0
uint8 PHASE_DIGGING=1
uint8 PHASE_LOADED=2
uint8 PHASE_DUMPING=3
std_msgs/Header header              # stamp: sample time of the estimate
float64 mass_kg                     # NaN when not valid
float64 sigma_kg
bool valid
uint8 phase
