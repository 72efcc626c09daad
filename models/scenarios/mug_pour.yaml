# A mug stands in the pile with its handle towards the robot; one bag lies across the handle,
# another leans on the far side of the rim. To pour, the robot needs the handle: the bag on it
# goes first (mug_handover.yaml is the same pile with the task that needs the far rim).
name: mug_pour
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: mug
task: pour
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
objects:
  - {spec: ../objects/mug_a.yaml, name: mug, xyz: [0.62, 0.0, 0.0], rpy_deg: [0, 0, 180]}
bags:
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.500,  0.062, 0.021], rpy_deg: [0, 0, 0]}
  - {name: red,    color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.500, -0.062, 0.021], rpy_deg: [0, 0, 0]}
  - {name: purple, color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.730,  0.000, 0.021], rpy_deg: [0, 0, 90]}
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.550,  0.000, 0.125], rpy_deg: [0, 0, 0]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.700,  0.000, 0.120], rpy_deg: [0, 0, 0]}
