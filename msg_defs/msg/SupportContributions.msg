# The decomposition of the vertical ground-reaction force (GRF) of one gait state
# (Anderson & Pandy 2003, Eqs. 2-7). Arrays are in the order of the SupportLayout with layout_id.
std_msgs/Header header          # stamp of the decomposed GaitState
float64 trial_time              # s
uint32 layout_id
float64[] fz_right              # N, vertical GRF on the right foot due to each contributor
float64[] fz_left               # N, left foot
float64[] fz_total              # N, both feet
float64[] com_az                # m/s^2, vertical acceleration of the centre of mass due to each
                                # contributor (gravity's includes -g)
float64[] fz_per_newton         # N/N, each muscle's fz_total per newton of its force (seed Fig. 5),
                                # one per contributor; NaN for contributors that are not muscles
float64 total_fz_right          # N, sum over all contributors
float64 total_fz_left
float64 total_fz_total
float64 measured_fz_right       # N, the input contact force (simulated springs or force plates)
float64 measured_fz_left
float64 measured_fz_total
float64 closure_error           # N, largest |total - measured| over right, left, total
float64 closure_error_bw        # the same in body weights
string[] enforced_points        # contact points held at zero acceleration this frame
string[] events                 # gait events at this frame: HS, FF, HO, MO, TO with foot, e.g. "HS_r"
uint8 STATUS_OK=0
uint8 STATUS_AFTER_GAP=1        # the previous state(s) of the stream were missed or dropped
uint8 status
