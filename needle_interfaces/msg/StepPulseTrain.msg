# One chunk of exact step times for one motor, computed ahead of time by the
# driver and validated against the timing rules it carries. A consumer emits
# step k at start_time + step_offsets[k] with direction directions[k].
std_msgs/Header header                 # stamp: when the chunk was built
string motor                           # "stage" (forward, PK265) or "swim" (STEP-SYN)
uint32 trajectory_id                   # increments with every accepted trajectory
uint32 sequence                        # chunk number within the trajectory, from 0
bool last                              # the final chunk of this trajectory
builtin_interfaces/Time start_time     # absolute time of offset 0
float64[] step_offsets                 # s after start_time, strictly increasing
int8[] directions                      # +1 or -1 for each step
int64 position_before                  # motor position in (micro)steps before this chunk's first step
int64 position_after                   # motor position after its last step
# The timing rules this chunk was built for (s)
float64 pulse_width                    # width of every step pulse emitted
float64 min_pulse_width
float64 min_step_spacing
float64 dir_setup
float64 dir_hold
