# A mixed pile of eight bags with same-colored distractors (two blue, two yellow, two green):
# red lies at the bottom in the middle, partly covered at both ends and one side. Also the
# eight-bag pile of scripts/bench_sim.py.
name: mixed_pile
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red,     color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.000, 0.021], rpy_deg: [0, 0, 0]}
  - {name: blue1,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.480, -0.020, 0.065], rpy_deg: [0, 0, 10]}
  - {name: yellow1, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.720,  0.020, 0.065], rpy_deg: [0, 0, -10]}
  - {name: green1,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.620,  0.100, 0.065], rpy_deg: [0, 0, 80]}
  - {name: blue2,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.500,  0.150, 0.110], rpy_deg: [0, 0, -30]}
  - {name: yellow2, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.700, -0.150, 0.021], rpy_deg: [0, 0, 60]}
  - {name: green2,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.760,  0.130, 0.110], rpy_deg: [0, 0, 45]}
  - {name: orange,  color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.500, -0.150, 0.021], rpy_deg: [0, 0, -60]}
