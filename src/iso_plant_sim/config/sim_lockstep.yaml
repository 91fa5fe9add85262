# Simulated bringup, lockstep at 10 kHz: the default rig, the paper's design, the paper's
# Sec. IV disturbance on z. Load with
#   ros2 launch iso_plant_sim sim_bringup.launch.py            (this file is the default)
#   ros2 run iso_plant_sim iso_plant_sim --ros-args --params-file <this file>
#   ros2 run iso_controller iso_controller_node --ros-args --params-file <this file>
# Each node takes its own section.
iso_plant_sim:
  ros__parameters:
    clock_mode: lockstep
    sample_rate_hz: 10000.0
    rig_file: ""                  # "" = the default rig shipped with iso_controller
    duration_s: 0.0               # 0 = run until stopped
    # The paper's 0.1 sin(2 pi 200 t^2): 0 to 400 Hz in 1 s, repeating.
    excitation:
      z: {kind: sweep, amplitude: 0.1, start_hz: 0.0, end_hz: 400.0, duration_s: 1.0}
    actuator_force_limit_n: 0.0   # 0 = no saturation
    force_noise_std_n: 0.0
    accel_noise_std: 0.0
    extra_delay_samples: 0

iso_controller:
  ros__parameters:
    mode: isotropic               # isotropic | decentralized | off
    eta: 0.5
    corner_frequency_hz: 5.0
    damping_ratio: 1.0
    decentralized_gain_i: 300.0
    sample_rate_hz: 10000.0
    highpass_hz: 1.0              # the paper's rig: 1 Hz high-pass, 600 Hz low-pass
    highpass_order: 2
    lowpass_hz: 600.0
    lowpass_order: 2
    delay_compensation: true
    loop_delay_samples: 0         # lockstep applies each command over the next interval
    force_limit_n: 0.0
    input: legs                   # legs: the six WrenchStamped topics; frame: sensor_frame
    rig_file: ""
