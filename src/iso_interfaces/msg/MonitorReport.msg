# What iso_monitor measures of the running loop, once a second (monitor/modes): per mode,
# eta, corner frequency and damping ratio fitted to eq. 27 on a sliding window of the
# base and payload accelerations, against the design on controller/design, and the loop's
# health since the previous report. Modes 1..6 in every array; NaN where not estimated.

# stamp: when the report was made; frame_id: the rig frame.
std_msgs/Header header

# The controller/design revision the window belongs to (the window restarts on a change).
uint32 design_revision

# The window the estimates come from.
uint64 first_sample_index
uint64 last_sample_index
float64 window_s               # length of the window, s of samples
uint32 welch_averages          # Welch segments averaged (H1 with a Hann window)
bool valid                     # the window is long enough and every mode could be fitted
string note                    # what the figures cannot support, or the last restart

# Estimates with their standard deviation (from the coherence of each frequency bin).
float64[6] eta
float64[6] eta_std
float64[6] corner_frequency_hz
float64[6] corner_frequency_hz_std
float64[6] damping_ratio
float64[6] damping_ratio_std
float64[6] mean_coherence      # over the fit band

# (estimate - design) / design, and the band beyond which a mode is warned about.
float64[6] eta_deviation
float64[6] corner_deviation
float64[6] damping_deviation
float64 warn_band              # relative
bool[6] drifted                # a mode outside warn_band of its design (WARN on /diagnostics)

# The loop's health since the previous report (from the command records).
uint64 samples                 # samples answered or missed
uint64 missing_samples         # gaps in the sample index of the records received
uint64 late_samples            # answered, but not within one period (in-process loops)
uint64 missed_samples          # not answered: a newer sample was already waiting (held)
uint64 held_samples            # answered by repeating a command (bad sample)
uint64 safe_state_samples      # zero force because of a fault
uint64 saturated_samples       # a leg command at force_limit_n
float64 worst_leg_force_n      # largest |command| of any leg, N
string fault                   # the controller's present fault ('' when running)
