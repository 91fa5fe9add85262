# Parameters of iso_daq_bridge with their defaults (docs/daq_bridge.md says what each does).
# Use: iso_daq_bridge --ros-args --params-file config/daq_bridge.yaml
iso_daq_bridge:
  ros__parameters:
    backend: udp                  # udp | nidaqmx
    calibration_file: ''          # '' = the installed calibration_default.yaml
    rig_name: ''                  # the rig file's name: a controller for another rig refuses
    sample_rate_hz: 1000.0        # Hz: stamps in sequence mode, slew limit per sample
    watchdog_samples: 20          # samples without a fresh command -> outputs at zero
    slew_limit_v_per_s: 0.0       # V/s at the DAQ outputs, 0 = no limit
    late_threshold_s: 0.0         # s behind the target clock that counts as late, 0 = off
    command_timeout_s: 0.05       # s; a lockstep frame unanswered this long gets a HOLD
    stamp_source: target          # target (timestamp field) | sequence (sample_stamp_ns)
    stamp_offset_ns: 0            # ns added to every stamp
    sequence_jump_samples: 10000  # further ahead is a wild sequence, dropped unless the next frame confirms it
    bias_window_samples: -1       # start-up bias window, samples; -1 = the calibration's
    publish_standard_topics: true # the six WrenchStamped and two Imu beside sensor_frame
    standard_topics_every: 1      # publish the standard topics for every N-th sample (sequence % N == 0)
    status_rate_hz: 5.0           # bridge/status and /diagnostics, Hz
    poll_timeout_s: 0.05          # s the acquisition thread waits on the backend per call (shutdown check)
    latency_log_file: ''          # '' = off; .npz of per-sample timestamps, written at shutdown
    realtime_priority: 0          # 0 = normal scheduling; 1..99 = SCHED_FIFO for all threads
    udp_bind_address: 127.0.0.1
    udp_port: 47100
    udp_target_address: ''        # '' = reply to the sender of the sensor frames
    udp_target_port: 0
    nidaqmx_terminal_config: RSE  # RSE | NRSE | DIFF | DEFAULT | PSEUDO_DIFF
    nidaqmx_ao_channels_per_device: 4   # a PCI-6229 has 4 analog outputs
