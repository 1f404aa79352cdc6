# A foot-ground contact point of a simulation (one of the seed's spring-damper units).
string name                     # model contact point, e.g. "heel_lat_r"
string foot                     # "r" or "l"
float64[3] position             # m, ground frame
float64[3] force                # N, ground on foot, ground frame
