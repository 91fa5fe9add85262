# Periodic status of the rig bridge (iso_daq_bridge): stream health, safety, calibration.
# Counters count since the bridge started.

std_msgs/Header header

string backend                 # 'udp' or 'nidaqmx'
string state                   # 'waiting', 'bias', 'running' or 'watchdog'
float64 sample_rate_hz         # nominal sample rate, Hz

# Sensor stream.
uint64 frames_received         # datagrams / hardware samples read
uint64 samples_published       # samples that reached the sensor topics
uint64 rejected_frames         # malformed frames dropped (sum of the reasons below)
uint64 rejected_truncated      # shorter than the header
uint64 rejected_bad_magic      # not a sensor frame (garbage)
uint64 rejected_wrong_version  # another protocol version
uint64 rejected_wrong_length   # length does not match the channel count
uint64 rejected_wrong_channel_count  # channel count differs from the calibration's
uint64 rejected_non_finite     # NaN or inf channel values
uint64 duplicate_frames        # the newest sequence again (dropped; its answer resent if known)
uint64 out_of_order_frames     # sequence older than the newest (dropped)
uint64 missing_samples         # samples skipped by sequence gaps (up to the jump bound)
uint64 sequence_jumps_dropped  # frames too far ahead, dropped as a wild sequence
uint64 sequence_jumps          # jumps the next frame confirmed: the stream resynchronised
uint16 protocol_version        # of the newest accepted frame (answers speak it)
uint64 readback_samples        # samples whose applied force is the target's read-back (v2)
uint64 late_frames             # arrived later than late_threshold_s behind the target clock
uint64 session_restarts        # target restarts seen (new session id)
uint64 saturated_samples       # samples with at least one channel at saturation
string[] saturated_channels    # channels that have saturated at least once
uint64 last_sequence           # newest accepted sequence number

# Actuator commands and outputs.
uint64 commands_received       # actuator_command messages received
uint64 commands_applied        # written to the outputs
uint64 commands_refused        # NaN/inf or wrong size: refused
uint64 commands_unmatched      # stamp matches no recent sample
uint64 commands_stale          # answer a sample already answered (one answer per sample)
uint64 commands_missed         # lockstep frames answered by a HOLD after command_timeout_s
bool watchdog_active           # outputs forced to zero: no fresh command in time
uint64 watchdog_trips
uint64 samples_since_command
uint64 outputs_clipped         # command frames with a channel clipped to the output range
uint64 outputs_slew_limited    # command frames limited by the slew rate
float64[] last_output_v        # last output voltages sent, V, calibration output order

# Calibration.
bool bias_done                 # start-up bias window complete
uint64 bias_samples
uint64 bias_restarts           # bias windows run again after a target restart
float64[] channel_offsets_v    # offsets in use, V, calibration input order

# Added latency inside the bridge, microseconds, over the last status period.
float64 sensor_latency_median_us   # datagram arrival (kernel stamp) -> last topic published
float64 sensor_latency_p99_us
float64 command_latency_median_us  # command callback entry -> output frame sent
float64 command_latency_p99_us
