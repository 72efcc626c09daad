name: hierarchical_line
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  # Branches are lines of bags, each draping its end over the previous one. Branch A (a1, a2)
  # starts on red's +y long side and blocks every grasp of red; branch B (b1, b2, b3) starts on
  # red's -x end and blocks only grasps near that end. The NBO plan removes a2, a1 (then red: 3
  # actions); a top-first baseline alternates between the two tops and removes nearly everything.
  - {name: red, color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.030, 0.021], rpy_deg: [0, 0, 0]}
  - {name: a1,  color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.060, 0.065], rpy_deg: [0, 0, 90]}
  - {name: a2,  color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.170, 0.110], rpy_deg: [0, 0, 90]}
  - {name: b1,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.490, -0.060, 0.065], rpy_deg: [0, 0, 0]}
  - {name: b2,  color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.450, -0.130, 0.110], rpy_deg: [0, 0, 90]}
  - {name: b3,  color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.520, -0.170, 0.155], rpy_deg: [0, 0, 0]}
