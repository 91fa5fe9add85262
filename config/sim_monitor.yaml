# The simulated rig to watch with the live monitor (docs/monitor.md): iso_sim_rig in
# lockstep at 10 kHz (exact physics, about 1.4 times real time here), the paper's design,
# and a random base motion on all six axes along the direction that moves every mode of the
# default rig alike, so that the monitor sees all six modes (a floor moving along z alone
# moves mode 3 only, and the monitor then reports the others as not excited).
#   iso_sim_rig --ros-args --params-file config/sim_monitor.yaml &
#   iso_monitor --ros-args --params-file config/monitor.yaml
# then tune live: ros2 param set /iso_controller corner_frequency_hz 7.0
iso_plant_sim:
  ros__parameters:
    clock_mode: lockstep
    sample_rate_hz: 10000.0
    rig_file: ""
    duration_s: 0.0                 # 0: until Ctrl-C
    excitation:
      x: {kind: random, amplitude: 0.0086, start_hz: 1.0, end_hz: 200.0, seed: 1}
      y: {kind: random, amplitude: 0.0086, start_hz: 1.0, end_hz: 200.0, seed: 2}
      z: {kind: random, amplitude: 0.0058, start_hz: 1.0, end_hz: 200.0, seed: 3}
      rx: {kind: random, amplitude: 0.05, start_hz: 1.0, end_hz: 200.0, seed: 4}
      ry: {kind: random, amplitude: 0.05, start_hz: 1.0, end_hz: 200.0, seed: 5}
      rz: {kind: random, amplitude: 0.0306, start_hz: 1.0, end_hz: 200.0, seed: 6}

iso_controller:
  ros__parameters:
    mode: isotropic
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    sample_rate_hz: 10000.0
    loop_delay_samples: 0           # lockstep applies each command over the next interval
