# The target is fully hidden: two bags lie across it side by side, 1.6 cm apart (together they
# cover its top and drape over its long sides), a third lies along it on top of both, covering
# the seam. The gap lets a finger go down between the two, so either can be taken once the
# third is gone (4 mm was too narrow: with the third gone, neither could be grasped). Taking
# the third usually drags one of the two off the target's rounded edge.
name: buried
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
  - {name: blue,   color: [0.10, 0.25, 0.80], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.5505, 0.000, 0.065], rpy_deg: [0, 0, 90]}
  - {name: yellow, color: [0.90, 0.80, 0.10], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.6495, 0.000, 0.110], rpy_deg: [0, 0, 90]}
  - {name: green,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.600,  0.000, 0.155], rpy_deg: [0, 0, 0]}
