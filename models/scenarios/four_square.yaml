# Four square (paper Sec. VI, Fig. 4): the red target lies in the middle of a pinwheel of four
# bags, each draping one of its ends over red. orange and green cover red's two ends (4 cm
# each), blue and yellow its two long sides, where the fingers must go down: blue red's +y side
# from its -x end to 5.5 cm short of its +x end, yellow red's -y side the other way round;
# orange and green lie on blue's and yellow's inner corners. No single removal leaves a strip
# of red free on both long sides (checked on ground truth by the oracle in trials 0-4): every
# planner must take two bags first, blue and yellow (red's middle), orange and blue (its -x end)
# or green and yellow (its +x end); a wrong first choice costs a third.
name: four_square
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
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.5725, 0.090, 0.065], rpy_deg: [0, 0, 90]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.6275, -0.090, 0.065], rpy_deg: [0, 0, 90]}
  - {name: orange, color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.500,  0.000, 0.110], rpy_deg: [0, 0, 0]}
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.700,  0.000, 0.110], rpy_deg: [0, 0, 0]}
