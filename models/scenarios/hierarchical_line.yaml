# Hierarchical line (paper Sec. VI, Fig. 5): two stacked branches lie on the red target.
# Branch A (a1, a2) is the one that matters: a1 lies on red, parallel to it, and overhangs red's
# +y long side along its whole length, so no straddle grasp of red is possible while a1 is there
# (the fingers must go down beside both long sides); a2 drapes its end over a1's +y side.
# Branch B (b1, b2, b3) lies on red's -x tip, where no grasp of red goes anyway. NBO sees that
# the best grasp box is covered by branch A only and removes branch A (a2 and/or a1), then takes red (2-3 actions); a
# top-first baseline takes the largest free top each time: branch B's bags are larger and higher,
# so it clears b3, b2, b1 before a2 and a1, then red (6 actions).
name: hierarchical_line
bag_model: lumped
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red
task: null
place: [0.30, -0.45, 0.05]
drop: [0.30, 0.45, 0.05]
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}
bags:
  - {name: red, color: [0.80, 0.10, 0.10], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.600, -0.030, 0.021], rpy_deg: [0, 0, 0]}
  - {name: a1,  color: [0.10, 0.25, 0.80], size: [0.14, 0.075, 0.035], mass: 0.10, xyz: [0.605, -0.005, 0.066], rpy_deg: [0, 0, 0]}
  - {name: a2,  color: [0.90, 0.80, 0.10], size: [0.12, 0.075, 0.035], mass: 0.10, xyz: [0.615,  0.075, 0.105], rpy_deg: [0, 0, 90]}
  - {name: b1,  color: [0.10, 0.65, 0.20], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.510, -0.105, 0.065], rpy_deg: [0, 0, 90]}
  - {name: b2,  color: [0.95, 0.50, 0.05], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.510, -0.200, 0.110], rpy_deg: [0, 0, 90]}
  - {name: b3,  color: [0.55, 0.20, 0.70], size: [0.14, 0.085, 0.04],  mass: 0.12, xyz: [0.440, -0.215, 0.155], rpy_deg: [0, 0, 0]}
