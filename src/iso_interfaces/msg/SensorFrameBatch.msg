# Consecutive sensor samples of an in-process loop (iso_rig, iso_sim_rig), published off the
# loop in batches so that every sample of a 10 kHz session reaches the graph and the bags.
# Row k holds sample first_sample_index + k; the fields mean what SensorFrame's mean.

# stamp: the first sample's stamp; frame_id: the rig frame.
std_msgs/Header header

# Index of the first sample at its source, and the number of samples in the batch.
uint64 first_sample_index
uint32 count

# Per sample, count values: the sample's stamp, integer ns (the same clock as header.stamp).
int64[] stamp_ns

# Per sample, 6 values each, row-major (sample, channel): count * 6 values.
float64[] leg_force       # axial leg force f_s, N, legs 1..6
float64[] applied_force   # force the actuators held over the interval ending at the sample, N
float64[] base_accel      # [m/s^2 x3, rad/s^2 x3] at the rig-frame origin
float64[] payload_accel   # same layout, at the payload's centre of mass
