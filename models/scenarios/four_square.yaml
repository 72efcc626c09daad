# Four square (paper Sec. VI, Fig. 4): the red target lies in the middle of a square of four bags,
# each draping one of its ends over one edge of red. orange and green cover red's two ends,
# yellow and blue its two long sides, where the fingers must go down; yellow's inner end lies
# under green. Grasping red needs both long sides free somewhere along its free middle: green,
# yellow and blue must go first (3 actions); blue's inner corner touches orange's, so small start
# deviations can put it under orange, which then becomes a 4th bag to remove.
name: four_square
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red,    color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, 0.000, 0.021], rpy_deg: [0, 0, 0]}
  - {name: orange, color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.490, 0.000, 0.065], rpy_deg: [0, 0, 0]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.625, -0.100, 0.065], rpy_deg: [0, 0, 90]}
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.710, -0.030, 0.110], rpy_deg: [0, 0, 0]}
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600, 0.100, 0.110], rpy_deg: [0, 0, 90]}
