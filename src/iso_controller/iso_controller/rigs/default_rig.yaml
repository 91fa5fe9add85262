# Default 6-UPS rig (docs/control_law.md, Model). It reproduces the paper's Sec. II.B natural
# frequencies (42.08, 42.08, 82.03, 83.28, 114.65, 114.65 Hz); the paper's own parameter set
# (its reference [26]) is not available.
#
# Rig frame ("rig_base"): origin at the centre of the base joint circle, x forward, y left,
# z up from base to payload (REP 103). All lengths in m, masses in kg, inertia in kg m^2.
name: default_6ups
legs:
  # Joint coordinates, one row per leg; leg i joins base_joints[i] to payload_joints[i].
  # Base joints on radius 0.150 m at -10, 10, 110, 130, 230, 250 deg, z = 0.
  base_joints:
    - [0.147721162952, -0.026047226650, 0.0]
    - [0.147721162952, 0.026047226650, 0.0]
    - [-0.051303021499, 0.140953893118, 0.0]
    - [-0.096418141453, 0.114906666468, 0.0]
    - [-0.096418141453, -0.114906666468, 0.0]
    - [-0.051303021499, -0.140953893118, 0.0]
  # Payload joints on radius 0.100 m at -50, 50, 70, 170, 190, 290 deg, z = 0.050 m.
  payload_joints:
    - [0.064278760969, -0.076604444312, 0.05]
    - [0.064278760969, 0.076604444312, 0.05]
    - [0.034202014333, 0.093969262079, 0.05]
    - [-0.098480775301, 0.017364817767, 0.05]
    - [-0.098480775301, -0.017364817767, 0.05]
    - [0.034202014333, -0.093969262079, 0.05]
  stiffness: 3.033e+6     # N/m, axial, each leg (piezo stack + flexures)
  damping: 100.0          # N s/m, axial, each leg
payload:
  mass: 14.25             # kg
  center_of_mass: [0.0, 0.0, 0.078]   # m, in the rig frame
  # About the centre of mass, rig-frame axes (a flat disc).
  inertia:
    - [0.2577, 0.0, 0.0]
    - [0.0, 0.2577, 0.0]
    - [0.0, 0.0, 0.5141]
