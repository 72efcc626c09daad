# A generated mug, mug_2812_5 (random_mugs(seed=2812, n=6) in models/household.py:
# radius 0.0392, height 0.1198, handle 0.0331 / 0.0069 m), in the pile of mug_pour.yaml
# laid around it; the task: handover. Written by
# python -m models.household --random-mugs 6 --seed 2812.
name: mug_2812_5_handover
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: mug
task: handover
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
objects:
  - {spec: ../objects/mugs_2812/mug_2812_5.yaml, name: mug, xyz: [0.60, 0.0, 0.0], rpy_deg: [0, 0, 90]}
bags:
  - {name: green, color: [0.1, 0.65, 0.2], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, 0.129, 0.021], rpy_deg: [0, 0, 0]}
  - {name: cyan, color: [0.1, 0.7, 0.75], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.124, 0.021], rpy_deg: [0, 0, 0]}
  - {name: purple, color: [0.55, 0.2, 0.7], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.466, 0.000, 0.021], rpy_deg: [0, 0, 90]}
  - {name: blue, color: [0.1, 0.25, 0.8], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, 0.094, 0.123], rpy_deg: [0, 0, 0]}
  - {name: orange, color: [0.95, 0.55, 0.1], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.124, 0.062], rpy_deg: [0, 0, 0]}
  - {name: yellow, color: [0.9, 0.8, 0.1], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, -0.069, 0.155], rpy_deg: [0, 0, 0]}
