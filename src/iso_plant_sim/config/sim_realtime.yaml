# Simulated bringup against the wall clock at 1 kHz, like hardware: what a Python loop over
# DDS sustains on a small machine (docs/performance.md). Each command acts from the next
# sample on, so the controller knows one sample of loop delay and compensates it. At 1 kHz
# the paper's 5 Hz design is stable but no longer isotropic (docs/control_law.md).
iso_plant_sim:
  ros__parameters:
    clock_mode: realtime
    sample_rate_hz: 1000.0
    rig_file: ""
    duration_s: 0.0
    excitation:
      z: {kind: random, amplitude: 0.05, start_hz: 1.0, end_hz: 200.0, seed: 1}

iso_controller:
  ros__parameters:
    mode: isotropic
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    sample_rate_hz: 1000.0
    highpass_hz: 1.0
    lowpass_hz: 300.0             # must stay below the 500 Hz Nyquist frequency
    delay_compensation: true
    loop_delay_samples: 1
    input: frame                  # one message per sample: what keeps up in real time
    # A free-running loop over DDS misses and delays commands (docs/performance.md); without
    # a limit the isotropic law then runs away and the supervisor's fault_force_n stop trips
    # again and again. 50 N bounds the loop, as in the long-run measurement
    # (bench/bench_long_run.py --force-limit).
    force_limit_n: 50.0
    rig_file: ""
