# Two touching bags of the same color: blue_b lies with one end on blue_a and leans down to the
# table, so from above they form one blue blob that only a depth step separates. Perception must
# split them with the depth refinement of RGB2D (color alone cannot) and find blue_b on top of
# blue_a. The red target lies apart, untouched. All bags are 14 x 8.5 x 4 cm, graspable across
# their short side (16 x 11 cm bags were wider than the gripper could take).
name: twin_touching
bag_model: lumped
seed: 300
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.02]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red, color: [0.8, 0.1, 0.1], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.52, -0.16, 0.025], rpy_deg: [0, 0, 0]}
  - {name: blue_a, color: [0.1, 0.2, 0.8], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.58, 0.04, 0.025], rpy_deg: [0, 0, 0]}
  - {name: blue_b, color: [0.1, 0.2, 0.8], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.685, 0.055, 0.075], rpy_deg: [0, 8, 0]}
