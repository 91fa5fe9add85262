# An asymmetric, lightly damped 6-UPS rig, for checking that frequency-response estimates hold
# when the modes ring for seconds (docs/bags.md, Estimating a transmissibility). It is the
# default rig (default_rig.yaml) with every joint moved by up to 6 mm, a heavier payload with
# an off-centre centre of mass and an inertia with a product term, and less leg damping:
# modes at 27.05, 33.89, 76.05, 88.90, 102.58, 107.11 Hz, open-loop damping ratios
# c/k omega_i / 2 = 0.0020 to 0.0080, slowest ring-down 1/(zeta omega) = 2.9 s (mode 1).
#
# Rig frame ("rig_base"): origin at the centre of the base joint circle, x forward, y left,
# z up from base to payload (REP 103). All lengths in m, masses in kg, inertia in kg m^2.
name: asymmetric_light_damping
legs:
  base_joints:
    - [0.150567, -0.020134, 0.0]
    - [0.148909, 0.031655, 0.0]
    - [-0.054626, 0.141557, 0.0]
    - [-0.095785, 0.115479, 0.0]
    - [-0.093547, -0.117058, 0.0]
    - [-0.045801, -0.139038, 0.0]
  payload_joints:
    - [0.068656, -0.072341, 0.052512]
    - [0.061416, 0.071531, 0.049983]
    - [0.035568, 0.088001, 0.047986]
    - [-0.092663, 0.0148, 0.052213]
    - [-0.103492, -0.018105, 0.053834]
    - [0.033107, -0.093756, 0.050307]
  stiffness: 3.033e+6     # N/m, axial, each leg
  damping: 72.0           # N s/m, axial, each leg
payload:
  mass: 17.0              # kg
  center_of_mass: [0.006, -0.004, 0.085]   # m, in the rig frame
  # About the centre of mass, rig-frame axes.
  inertia:
    - [0.55, 0.03, 0.0]
    - [0.03, 0.42, 0.0]
    - [0.0, 0.0, 0.42]
