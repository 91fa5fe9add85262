# The law the controller runs and the model it was designed on, for tools off the control
# path (iso_monitor): enough to put a session's accelerations into modal coordinates and to
# compare what is measured with what was designed. Published on controller/design, latched
# (reliable, transient local, depth 1), at start and after every law change.

# stamp: when the law was installed; frame_id: the rig frame.
std_msgs/Header header

# Counts the law changes since the controller started (0: the law it started with).
uint32 revision

string mode                    # isotropic, decentralized or off
string design                  # continuous or discrete (docs/control_law.md)
string model_source            # where the modes come from (rig file, identification file...)

# Design parameters (eq. 26 of the paper).
float64 eta                    # rate of low-frequency transmissibility, dimensionless
float64 corner_frequency_hz    # corner frequency f_c, Hz
float64 damping_ratio          # active damping ratio zeta_a, dimensionless
float64 sample_rate_hz         # controller sample rate, Hz
float64 force_limit_n          # largest leg force commanded, N (0: no limit)

# The loop's band-limiting filter L(s): Butterworth high-pass times low-pass (a corner of
# 0 Hz: that filter is off). A measured transmissibility divided by it gives the design.
float64 highpass_hz
uint8 highpass_order
float64 lowpass_hz
uint8 lowpass_order

# The model of the modes 1..6 the law was built on.
float64[6] natural_frequencies_hz  # open-loop natural frequencies, Hz
float64 c_over_k                   # leg damping over leg stiffness, s
# Modal coordinates, row-major 6x6 each: a base acceleration a (rig-frame origin,
# [m/s^2 x3, rad/s^2 x3]) moves mode i by d_i = (base_to_modal a)_i; a payload acceleration
# q (at its centre of mass) is the modal q_i = (payload_to_modal q)_i. Mode i's
# transmissibility is q_i / d_i (eq. 27).
float64[36] base_to_modal
float64[36] payload_to_modal
