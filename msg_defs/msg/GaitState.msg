# One instant of a gait trial: kinematics, muscle and actuator forces, foot-ground contact.
# SI units. Ground frame: z up, x forward, y left (REP 103). Names travel with every state,
# as in sensor_msgs/JointState, so any publisher's order is accepted and checked against the model.
std_msgs/Header header          # stamp: when the state was sampled (or replayed); frame_id: "ground"
float64 trial_time              # s since the start of the trial
string model                    # model the names refer to: "default" or an .osim file name
float64 body_weight             # N
string[] coordinate_names       # generalized coordinates of the model
float64[] q                     # rad or m
float64[] qd                    # rad/s or m/s
float64[] qdd                   # rad/s^2 or m/s^2
string[] muscle_names
float64[] muscle_forces         # N, tension positive
string[] actuator_names         # residual and reserve (coordinate) actuators
float64[] actuator_forces       # N or N m, along the actuator's coordinate
ContactPoint[] contact_points   # simulation: the foot-ground spring points
FootLoad[] foot_loads           # recording: force-plate loads, one per foot
