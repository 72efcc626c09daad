# A fan of cards: two bags fanned out over red's +x end (turned +45 and -40 degrees, the second on
# top of the first); red's -x half stays visible and graspable only once the fan's lower card no
# longer covers its +y side near the middle. A green distractor lies apart on the table.
name: fan
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.02]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red,    color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.000, 0.021], rpy_deg: [0, 0, 0]}
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.680,  0.040, 0.065], rpy_deg: [0, 0, 45]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.690, -0.030, 0.110], rpy_deg: [0, 0, -40]}
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.480,  0.150, 0.021], rpy_deg: [0, 0, 20]}
