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
  - {name: red, color: [0.8, 0.1, 0.1], size: [0.16, 0.11, 0.04], mass: 0.15, xyz: [0.60, 0.0, 0.025], rpy_deg: [0, 0, 0]}
