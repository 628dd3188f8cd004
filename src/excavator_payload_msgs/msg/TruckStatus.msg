# The truck being loaded, on /excavator/payload/truck_status (latched) after every change.
std_msgs/Header header
uint32 truck_number
uint32 lifts
float64 total_kg
float64 sigma_kg                    # 1-sigma uncertainty of total_kg
float64 target_kg                   # 0: no target set
float64 remaining_kg                # target_kg - total_kg (negative when overloaded); 0 without a target
bool overloaded
