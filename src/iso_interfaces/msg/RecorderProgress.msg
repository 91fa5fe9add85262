# What a recorder (iso_record) has written so far, on `recorder/progress` (reliable,
# keep-last 1). A lockstep simulator waiting for recorders (wait_for_subscribers) runs no
# more than recorder_lead_samples ahead of the slowest of them, so a recording that falls
# behind holds the simulation instead of losing samples.

std_msgs/Header header
string recorder               # the recorder's node name (fully qualified)
string[] topics               # the sample-carrying topics recorded, as in the bag
int64[] last_sample_index     # per topic, the newest sample index written (-1: none yet)
uint64[] samples_written      # per topic, samples written
uint64 missing_samples        # gaps in the sample indices, summed over the counted topics
