# A mixed pile of eight bags in three layers with same-colored distractors (two blue, two
# yellow, two green). Red lies at the bottom in the middle between orange and blue1; yellow1 and
# yellow2 drape over its two ends, green1 and green2 bridge from its long sides to blue1 and
# orange, and blue2 drapes over yellow2's far end. Red's middle stays visible but
# both long sides are blocked (by green1 and green2). Also the eight-bag pile
# of scripts/bench_sim.py.
name: mixed_pile
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.02]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red,     color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.000, 0.021], rpy_deg: [0, 0, 0]}
  - {name: orange,  color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.160, 0.021], rpy_deg: [0, 0, 0]}
  - {name: blue1,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.160, 0.021], rpy_deg: [0, 0, 0]}
  - {name: yellow1, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.490,  0.000, 0.065], rpy_deg: [0, 0, 0]}
  - {name: yellow2, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.710,  0.010, 0.065], rpy_deg: [0, 0, 0]}
  - {name: green1,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.610,  0.090, 0.110], rpy_deg: [0, 0, 90]}
  - {name: green2,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.590, -0.090, 0.110], rpy_deg: [0, 0, 90]}
  - {name: blue2,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.775, 0.010, 0.110], rpy_deg: [0, 0, 0]}
