# The contributors of a support stream, in the order of every SupportContributions array.
# Published once per stream on a latched (transient-local) topic and whenever it changes;
# each SupportContributions names the layout it uses by layout_id.
std_msgs/Header header
uint32 layout_id                # CRC-32 of the names, kinds, groups and sides below
string model
float64 body_weight             # N
string[] names                  # muscles and actuators by model name; gravity, velocity, ligaments,
                                # contact_unenforced, inertial
string[] kinds                  # muscle | gravity | velocity | ligament | actuator | contact | inertial
string[] groups                 # seed group (SOL, GAS, VAS, GMAX, ...) or the kind for non-muscles
string[] sides                  # "r", "l" or "" (trunk, whole body)
