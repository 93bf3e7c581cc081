# The axial load the forward stage must push against, from the tissue simulation.
std_msgs/Header header
float64 force                 # N, positive opposes forward (insertion) motion
float64 velocity              # m/s, stage velocity the load was computed at
