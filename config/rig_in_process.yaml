# The rig in one process at the paper's 10 kHz: iso_rig (docs/loop.md).
#   iso_rig --ros-args --params-file config/rig_in_process.yaml
# Try it on loopback with the emulated target (a second shell):
#   iso_rig_emulator --mode realtime --rate-hz 10000 --excitation sine --frequency-hz 10
# Both nodes live in the one process and read their own section; the sample rates must
# agree (iso_rig refuses to start otherwise).
iso_controller:
  ros__parameters:
    mode: isotropic
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    sample_rate_hz: 10000.0
    highpass_hz: 1.0
    # lowpass_hz left out: 600 Hz, or 0.3 x sample_rate_hz where that is lower (300 Hz at
    # 1 kHz), so a change of the rate alone starts (the paper: 600 Hz at 10 kHz).
    delay_compensation: true
    loop_delay_samples: 1           # a free-running target applies a command one sample on
    # N: your actuators' limit. 50 N bounds the loop when samples are missed (a busy rig
    # PC, or the emulator on a small machine), which the paper's design does not survive
    # unbounded (docs/loop.md); 0: no limit.
    force_limit_n: 50.0
    per_sample_topics_every: 100    # sensor_frame, actuator_command, standard topics at 100 Hz
    publish_period_s: 0.01          # every sample goes out on the *_batch topics this often

iso_daq_bridge:
  ros__parameters:
    backend: udp                    # udp | nidaqmx (hardware-timed single point)
    rig_name: default_6ups          # must be the rig the controller's rig_file describes
    sample_rate_hz: 10000.0
    udp_bind_address: 127.0.0.1     # the rig PC's address on the target's network
    udp_port: 47100
    watchdog_samples: 20
    bias_window_samples: -1         # -1: the calibration file's
    status_rate_hz: 5.0
    loop.switch_interval_s: 0.0001  # GIL switch interval for the loop thread
    loop.slice_s: 0.0001            # scheduler slice: a frame wakes the loop at once (docs/loop.md)
    loop.busy_poll_s: 0.0001        # spin on the socket up to one period: wakes in us, costs a core
    loop.realtime_priority: 0       # 1..99: SCHED_FIFO for the loop thread
    loop.cpu_affinity: [-1]         # e.g. [1] with isolcpus=1 on the rig PC
    loop.lock_memory: false
    loop.gc_freeze: false
    loop.summary_file: ''           # a JSON run summary at shutdown
