# The tissue simulation's state at one instant. Forces are the tissue's force on
# the needle resolved along the insertion axis (positive opposes forward motion).
std_msgs/Header header
string phase                  # outside | pre_puncture | punctured
string layer                  # name of the layer the tip is in ("" outside)
int32 layer_index             # -1 outside
float64 depth                 # m, tip depth past the tissue surface
float64 inserted_length       # m, needle length inside the tissue
float64 stiffness_force       # N, pre-puncture capsule force a1 z + a2 z^2
float64 cutting_force         # N, post-puncture tip force
float64 friction_force        # N, modified Karnopp friction along the shaft
float64 axial_force           # N, total the forward stage must overcome
float64 lateral_force         # N, tissue reaction normal to the needle at the tip
float64 tip_deflection        # m, lateral tip deflection caused by the tissue
float64 bending_energy        # J, elastic energy transferred to the tissue/needle
float64 puncture_time         # s since the run started; NaN before puncture
