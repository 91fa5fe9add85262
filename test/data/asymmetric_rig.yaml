# An asymmetric 6-UPS rig for the tests (test_discrete_design.py): the default rig's
# geometry with uneven joint circles, an off-centre payload and an inertia with products,
# so that no two modes share a frequency and Psi mixes every leg.
# Rig frame ("rig_base"): origin at the centre of the base joint circle, z up; SI units.
name: asymmetric_test_rig
legs:
  base_joints:
    - [0.150, -0.020, 0.0]
    - [0.145, 0.032, 0.0]
    - [-0.046, 0.145, 0.0]
    - [-0.100, 0.110, 0.0]
    - [-0.090, -0.120, 0.0]
    - [-0.058, -0.135, 0.0]
  payload_joints:
    - [0.070, -0.072, 0.05]
    - [0.060, 0.080, 0.05]
    - [0.030, 0.098, 0.05]
    - [-0.095, 0.022, 0.05]
    - [-0.101, -0.012, 0.05]
    - [0.040, -0.090, 0.05]
  stiffness: 3.033e+6     # N/m, axial, each leg
  damping: 100.0          # N s/m, axial, each leg
payload:
  mass: 11.0              # kg
  center_of_mass: [0.012, -0.008, 0.085]   # m, in the rig frame
  inertia:
    - [0.2300, 0.0080, -0.0050]
    - [0.0080, 0.2900, 0.0060]
    - [-0.0050, 0.0060, 0.4700]
