# A small blue mug turned 120 degrees, its handle towards the robot's left under a bag held up
# by another; on the far side of the rim a bag leans from a stack. To pour the robot needs the
# handle (mug_c_handover.yaml: the same pile, the task that needs the rim).
name: mug_c_pour
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: mug
task: pour
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
objects:
  - {spec: ../objects/mug_c.yaml, name: mug, xyz: [0.66, 0.04, 0.0], rpy_deg: [0, 0, 120]}
bags:
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.586, 0.170, 0.021], rpy_deg: [0, 0, 30]}
  - {name: red,    color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.725, -0.065, 0.021], rpy_deg: [0, 0, 30]}
  - {name: purple, color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.520, -0.050, 0.021], rpy_deg: [0, 0, 90]}
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.614, 0.121, 0.095], rpy_deg: [0, 0, 30]}
  - {name: orange, color: [0.95, 0.55, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.725, -0.065, 0.062], rpy_deg: [0, 0, 30]}
  - {name: white,  color: [0.95, 0.95, 0.95], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.700, -0.015, 0.125], rpy_deg: [0, 0, 30]}
