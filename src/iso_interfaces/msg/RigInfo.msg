# What a rig process (iso_plant_sim, iso_daq_bridge) samples, announced once on `rig_info`
# (reliable, transient local: a controller that starts later still gets it). A controller
# on topics compares it with its own settings and refuses to command a rig that disagrees.

std_msgs/Header header
string source                 # the announcing node: iso_plant_sim or iso_daq_bridge
string rig_name               # the rig's name (its rig file's `name`); '' = not stated
float64 sample_rate_hz        # the rate the rig samples at, Hz
