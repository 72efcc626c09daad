# Hierarchical line (paper Sec. VI, Fig. 5): two stacked branches lie on the red target.
# Red is short (11.5 cm: too long to grasp end to end), so the fingers, which go down beside its two long sides, have nowhere
# to go while a1 drapes its end over red's +y long side. Branch A: a1, with a2 draped over a1's far
# end (a1's middle stays free to grasp). Branch B is a line (b1 on red's -x tip, b2 on b1's far end, b3 on b2's) on red's -x tip, which no grasp
# of red needs. NBO sees that the best grasp box is covered by branch A only, takes a1 (or a2 then
# a1), then red: 2-3 actions. A top-first baseline takes the largest free top each time; branch B's
# bags are larger and higher, so it clears b3, b2, b1 before a2 and a1, then red (6 actions).
name: hierarchical_line
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.02]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red, color: [0.80, 0.10, 0.10], size: [0.115, 0.085, 0.04],  mass: 0.10, xyz: [0.600, -0.030, 0.021], rpy_deg: [0, 0, 0]}
  - {name: a1,  color: [0.10, 0.25, 0.80], size: [0.13, 0.090, 0.035], mass: 0.10, xyz: [0.605,  0.045, 0.066], rpy_deg: [0, 0, 90]}
  - {name: a2,  color: [0.90, 0.80, 0.10], size: [0.12, 0.075, 0.035], mass: 0.10, xyz: [0.605,  0.150, 0.105], rpy_deg: [0, 0, 90]}
  - {name: b1,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.495, -0.070, 0.066], rpy_deg: [0, 0, 0]}
  - {name: b2,  color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.450, -0.150, 0.110], rpy_deg: [0, 0, 90]}
  - {name: b3,  color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.520, -0.190, 0.155], rpy_deg: [0, 0, 0]}
