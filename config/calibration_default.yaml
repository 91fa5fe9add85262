# Default calibration of the rig's analog channels (matches config/default_rig.yaml).
# Read by iso_daq_bridge (raw volts -> SI) and by iso_rig_emulator (the inverse).
# Units: sensitivity_n_per_v N/V, sensitivity_mv_per_g mV/g, offsets and ranges V,
# positions m in the rig frame (origin at the centre of the base joint circle, z up).
# daq_channel is used only by the nidaqmx backend (an NI PCI-6229 as Dev1 for all inputs
# and legs 1-4, a second one as Dev2 for legs 5-6: a 6229 has only 4 analog outputs).
version: 1
name: default_6ups
bias:
  # Samples averaged at start-up, actuators held at zero, to estimate every channel's
  # offset (remove_bias: false keeps a channel's offset_v from this file).
  window_samples: 1000
plates:
  base: {frame: base_plate, reference_point: [0.0, 0.0, 0.0]}
  # The payload's 6-DOF acceleration is reported at its centre of mass (rig file).
  payload: {frame: payload_plate, reference_point: [0.0, 0.0, 0.078]}
inputs:
  # Axial force sensor of each leg through its charge amplifier: 50 N/V, +-10 V.
  - {name: leg_1_force, kind: force, leg: 1, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai0}
  - {name: leg_2_force, kind: force, leg: 2, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai1}
  - {name: leg_3_force, kind: force, leg: 3, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai2}
  - {name: leg_4_force, kind: force, leg: 4, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai3}
  - {name: leg_5_force, kind: force, leg: 5, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai4}
  - {name: leg_6_force, kind: force, leg: 6, sensitivity_n_per_v: 50.0, offset_v: 0.0, sign: 1, range_v: 10.0, daq_channel: Dev1/ai5}
  # base plate: single-axis seismic accelerometers, 1000 mV/g, at 3 points on radius
  # 0.12 m (90, 210, 330 deg), z = 0.0 m: one vertical and one tangential at each point,
  # which observes all 6 DOF (vertical: az, alpha_x, alpha_y; tangential: ax, ay, alpha_z).
  - {name: base_acc_90z, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.0, 0.12, 0.0], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai6}
  - {name: base_acc_90t, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.0, 0.12, 0.0], direction: [-1.0, 0.0, 0.0], daq_channel: Dev1/ai7}
  - {name: base_acc_210z, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [-0.103923048454, -0.06, 0.0], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai8}
  - {name: base_acc_210t, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [-0.103923048454, -0.06, 0.0], direction: [0.5, -0.866025403784, 0.0], daq_channel: Dev1/ai9}
  - {name: base_acc_330z, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.103923048454, -0.06, 0.0], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai10}
  - {name: base_acc_330t, kind: accel, plate: base, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.103923048454, -0.06, 0.0], direction: [0.5, 0.866025403784, 0.0], daq_channel: Dev1/ai11}
  # payload plate: single-axis seismic accelerometers, 1000 mV/g, at 3 points on radius
  # 0.08 m (90, 210, 330 deg), z = 0.05 m: one vertical and one tangential at each point,
  # which observes all 6 DOF (vertical: az, alpha_x, alpha_y; tangential: ax, ay, alpha_z).
  - {name: payload_acc_90z, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.0, 0.08, 0.05], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai12}
  - {name: payload_acc_90t, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.0, 0.08, 0.05], direction: [-1.0, 0.0, 0.0], daq_channel: Dev1/ai13}
  - {name: payload_acc_210z, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [-0.069282032303, -0.04, 0.05], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai14}
  - {name: payload_acc_210t, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [-0.069282032303, -0.04, 0.05], direction: [0.5, -0.866025403784, 0.0], daq_channel: Dev1/ai15}
  - {name: payload_acc_330z, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.069282032303, -0.04, 0.05], direction: [0.0, 0.0, 1.0], daq_channel: Dev1/ai16}
  - {name: payload_acc_330t, kind: accel, plate: payload, sensitivity_mv_per_g: 1000.0, offset_v: 0.0, sign: 1, range_v: 10.0,
     position: [0.069282032303, -0.04, 0.05], direction: [0.5, 0.866025403784, 0.0], daq_channel: Dev1/ai17}
outputs:
  # Piezo drive of each leg: 20 N per volt at the piezo, amplifier x12 (the paper's rig),
  # DAQ output +-10 V (so +-2400 N at the leg).
  - {name: leg_1_drive, leg: 1, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev1/ao0}
  - {name: leg_2_drive, leg: 2, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev1/ao1}
  - {name: leg_3_drive, leg: 3, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev1/ao2}
  - {name: leg_4_drive, leg: 4, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev1/ao3}
  - {name: leg_5_drive, leg: 5, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev2/ao0}
  - {name: leg_6_drive, leg: 6, actuator_gain_n_per_v: 20.0, amplifier_gain: 12.0, sign: 1, range_v: [-10.0, 10.0], daq_channel: Dev2/ao1}
