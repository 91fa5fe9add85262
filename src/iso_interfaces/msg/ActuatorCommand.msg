# Axial force command for the six legs of the Stewart platform, one per sensor sample.

# stamp: the stamp of the sensor sample this command answers (not the time it was computed).
std_msgs/Header header

# Index of the sensor sample this command answers (counts from 0 at controller start).
uint64 sample_index

# Axial leg force, N, legs 1..6 in the rig file's order.
# Positive pushes the payload away from the base.
float64[6] force

# True while the controller holds zero force because of a fault.
bool safe_state
