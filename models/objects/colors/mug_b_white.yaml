# mug_b's mesh and tasks in another color: a target the palette cannot pick out (near-white, table-grey, black)
name: mug_b_white
mesh: ../mug_b.obj
mass: 0.35
color: [0.93, 0.93, 0.91]
tasks:
  pour:
    part:
      center: [0.0665, 0.0, 0.0546]
      size: [0.041, 0.02, 0.0408]
    approach:
      axis: [-1.0, 0.0, 0.0]
      cone_deg: 30.0
  handover:
    part:
      center: [0.0, 0.0, 0.097]
      size: [0.096, 0.096, 0.018]
    approach:
      axis: [0.0, 0.0, -1.0]
      cone_deg: 30.0
