# Every channel of one sensor sample in one message: the control path's compact form.
# Published beside the standard topics (six WrenchStamped, two Imu) with the same values,
# so that a loop that cannot carry eight messages per sample can carry one.

# stamp: the sample time; frame_id: the rig frame (origin at the centre of the base
# joint circle, z up, REP 103).
std_msgs/Header header

# Index of the sample at its source (counts from 0 when the source starts).
uint64 sample_index

# Axial leg force from the force sensors, N, legs 1..6 in the rig file's order.
# Positive: the leg pushes the payload away from the base (f_s of eq. 1).
float64[6] leg_force

# Force the actuators held over the sample interval that ends at this sample, N, legs
# 1..6: what the DAQ actually wrote (after limits, watchdog, a late or missed command).
# The controller needs it for the passive leg force r = f_applied - f_s (eq. 1).
float64[6] applied_force

# Base plate acceleration at the rig-frame origin: [ax, ay, az] m/s^2, then
# [alpha_x, alpha_y, alpha_z] rad/s^2, rig-frame axes; vibration only (no gravity).
float64[6] base_accel

# Payload acceleration at its centre of mass, same layout and axes as base_accel.
float64[6] payload_accel
