# One weighed bucketful, published once on /excavator/payload/lift_report.
std_msgs/Header header              # stamp: end of the weighed interval; frame_id: machine name
uint32 lift_number                  # 1, 2, ... within the truck
uint32 truck_number                 # 1, 2, ...; reset_truck starts the next truck
builtin_interfaces/Time start       # start of the weighed interval (log time)
builtin_interfaces/Time end         # end of the weighed interval (log time)
float64 mass_kg                     # net: gross_kg - tare_kg when the carry-back tare is on, else gross_kg
float64 gross_kg                    # what the bucket carried, carry-back included
float64 tare_kg                     # empty-bucket reading after the dump (carry-back); 0 when not measured
float64 sigma_kg                    # 1-sigma uncertainty of mass_kg
string method                       # least_squares | analytical
bool partial                        # weighed from the valid samples a fault left (larger sigma_kg)
bool tared                          # tare_kg was measured and subtracted
string[] flags                      # further notes, e.g. top_up, no_tare, restored
