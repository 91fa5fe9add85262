# The simulated rig on the rig's in-process loop: iso_sim_rig (docs/loop.md), free-running
# at 10 kHz against the wall clock, with a target's watchdog, like iso_rig on hardware.
#   iso_sim_rig --ros-args --params-file config/sim_in_process.yaml
# clock_mode: lockstep runs the same loop as fast as the machine goes (exact physics).
iso_plant_sim:
  ros__parameters:
    clock_mode: realtime
    sample_rate_hz: 10000.0
    rig_file: ""
    duration_s: 0.0                 # 0: until Ctrl-C
    command_watchdog_samples: 20    # the target's watchdog: zero after 20 silent samples
    excitation:
      z: {kind: random, amplitude: 0.05, start_hz: 1.0, end_hz: 200.0, seed: 1}
    loop.switch_interval_s: 0.0001
    loop.slice_s: 0.0001
    loop.summary_file: ''

iso_controller:
  ros__parameters:
    mode: isotropic
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    sample_rate_hz: 10000.0
    # lowpass_hz left out: 600 Hz, or 0.3 x sample_rate_hz where that is lower (300 Hz at
    # 1 kHz), so a change of the rate alone starts (the paper: 600 Hz at 10 kHz).
    loop_delay_samples: 1           # realtime: a command acts from the next sample on
    # On a busy machine the loop misses samples; the limit keeps the design bounded then.
    force_limit_n: 50.0
    per_sample_topics_every: 100
