# Consecutive actuator commands of an in-process loop, one per sensor sample, published off
# the loop in batches (see SensorFrameBatch). Row k answers sample first_sample_index + k.

# stamp: the stamp of the first sample answered; frame_id: the rig frame.
std_msgs/Header header

uint64 first_sample_index
uint32 count

# Per sample, count values: stamp of the sample answered, integer ns.
int64[] stamp_ns

# Per sample, 6 values each, row-major (sample, leg): commanded axial force, N.
float64[] force

# Per sample: true while the loop holds zero force because of a fault.
bool[] safe_state

# Per sample: the loop's action, one of the ACTION_* values below.
uint8[] action

# Per sample: the command left before the next sample's deadline (within one period).
bool[] within_period

# Per sample: arrival of the sample to the command sent, ns (0 where not measured).
int64[] latency_ns

uint8 ACTION_RUN = 0        # the law ran on the sample
uint8 ACTION_HOLD = 1       # bad sample: the previous command repeated
uint8 ACTION_ZERO = 2       # fault: zero force (safe_state)
uint8 ACTION_MISSED = 3     # the deadline passed before the sample was handled: held
