# Periodic status of the isolation controller: design, model and loop health.

std_msgs/Header header

# Operating mode, as named by the controller node.
string mode

# Design parameters (eq. 26 of the paper).
float64 eta                    # rate of low-frequency transmissibility, dimensionless
float64 corner_frequency_hz    # corner frequency f_c, Hz
float64 damping_ratio          # active damping ratio zeta_a, dimensionless
float64 sample_rate_hz         # controller sample rate, Hz

# Model of the current payload and the gains derived from it, modes 1..6.
float64[6] natural_frequencies_hz  # open-loop natural frequencies, Hz
float64[6] g_p                     # proportional modal gains, dimensionless
float64[6] g_i                     # integral modal gains, 1/s
float64[6] g_ii                    # double-integral modal gains, 1/s^2
float64 psi_condition_number       # cond(Psi) = omega_max / omega_min, dimensionless

# Loop health since controller start.
uint64 samples                 # sensor samples processed
uint64 late_samples            # samples whose command was computed too late
uint64 missing_samples         # gaps in the sensor sample index
uint64 dropped_messages        # incomplete sensor sets discarded
float64 compute_time_median_us # median compute time per sample, microseconds
float64 compute_time_max_us    # maximum compute time per sample, microseconds
# Loop delay, samples. In-process (iso_rig, iso_sim_rig): measured, 1 + the whole periods in
# the median arrival-to-command time. On topics: the configured loop_delay_samples.
float64 loop_delay_samples

# Safety (docs/safety.md).
bool safe_state                # true while a fault holds the actuators at zero force
string fault                   # the reason of the present fault, empty when running
