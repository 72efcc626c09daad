# The pile of mug_a_pour.yaml with the task that needs the rim (thesis Table 4.1: handover).
name: mug_a_handover
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: mug
task: handover
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
objects:
  - {spec: ../objects/mug_a.yaml, name: mug, xyz: [0.56, -0.05, 0.0], rpy_deg: [0, 0, -90]}
bags:
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.560, -0.185, 0.021], rpy_deg: [0, 0, 0]}
  - {name: red,    color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.560,  0.080, 0.021], rpy_deg: [0, 0, 0]}
  - {name: purple, color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.660, -0.060, 0.021], rpy_deg: [0, 0, 90]}
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.560, -0.155, 0.100], rpy_deg: [0, 0, 0]}
  - {name: orange, color: [0.95, 0.55, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.560,  0.080, 0.062], rpy_deg: [0, 0, 0]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.560,  0.025, 0.130], rpy_deg: [0, 0, 0]}
