# mug_pour's pile with a table-grey (the table's own color) mug: the handle to the left (+y) under a bag, another bag
# leaning on the rim. Its color is one the palette cannot pick out from the table or the
# bags' shaded sides, so the robot finds it by its shape (systems/shape_target.py).
name: mug_grey_pour
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: mug
task: pour
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
objects:
  - {spec: ../objects/colors/mug_b_grey.yaml, name: mug, xyz: [0.60, 0.0, 0.0], rpy_deg: [0, 0, 90]}
bags:
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.135, 0.021], rpy_deg: [0, 0, 0]}
  - {name: cyan,   color: [0.10, 0.70, 0.75], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.130, 0.021], rpy_deg: [0, 0, 0]}
  - {name: purple, color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.460,  0.000, 0.021], rpy_deg: [0, 0, 90]}
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.100, 0.110], rpy_deg: [0, 0, 0]}
  - {name: orange, color: [0.95, 0.55, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.130, 0.062], rpy_deg: [0, 0, 0]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.075, 0.140], rpy_deg: [0, 0, 0]}
