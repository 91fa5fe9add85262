# The rig over topics at 1 kHz: iso_daq_bridge and iso_controller_node, two processes over
# DDS (docs/daq_bridge.md). What a Python loop over DDS sustains on a small machine
# (docs/performance.md); a faster target wants iso_rig (config/rig_in_process.yaml).
#   iso_daq_bridge --ros-args --params-file config/rig_topics.yaml &
#   iso_controller_node --ros-args --params-file config/rig_topics.yaml &
# Try it on loopback with the emulated target (a third shell):
#   iso_rig_emulator --mode realtime --rate-hz 1000 --excitation sine --frequency-hz 10
# Each node reads its own section; the rates and the rig must agree (the controller
# refuses to command a bridge that announces another, docs/nodes.md).
iso_daq_bridge:
  ros__parameters:
    backend: udp                    # udp | nidaqmx
    rig_name: default_6ups          # the rig the controller's rig_file describes
    sample_rate_hz: 1000.0
    udp_bind_address: 127.0.0.1     # the rig PC's address on the target's network
    udp_port: 47100
    watchdog_samples: 20            # samples without a fresh command -> outputs at zero
    standard_topics_every: 1        # the six WrenchStamped and two Imu for every sample

iso_controller:
  ros__parameters:
    mode: isotropic
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    sample_rate_hz: 1000.0
    highpass_hz: 1.0
    lowpass_hz: 300.0               # must stay below the 500 Hz Nyquist frequency
    delay_compensation: true
    loop_delay_samples: 1           # a free-running target applies a command one sample on
    input: frame                    # the bridge's sensor_frame: one message per sample
    # Late and missed commands over DDS would otherwise let the law run away into the
    # supervisor's fault_force_n stop (docs/loop.md); your actuators' limit, N.
    force_limit_n: 50.0
