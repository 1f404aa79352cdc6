# The ground-reaction load on one foot, as a force plate gives it.
string foot                     # "r" or "l"
string body                     # body the load is applied to, e.g. "calcn_r"
float64[3] force                # N, ground on foot, ground frame
float64[3] center_of_pressure   # m, ground frame
float64[3] free_torque          # N m, ground frame, about the centre of pressure
