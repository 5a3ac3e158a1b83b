# 3D dam break with a barrier (Koshizuka et al. 1995; paper Sec. 3.1.2): the paper's
# "computational domain of 4L x L x 3L", a closed box (the jet that runs up the far wall at
# 0.4 s meets its roof instead of leaving over an open wall's top), L = 0.146 m; a water column
# L x L x 2L against the x = 0 wall; a barrier 0.024 m thick (x), spanning the width, 0.048 m
# high, on the floor at mid-tank (x = 2L).  ~43,000 fluid.
name: dam_break_3d_obstacle
dimension: 3
container: {lower: [0.0, 0.0, 0.0], upper: [0.584, 0.146, 0.438], open_top: false}
fluid_blocks:
  - {lower: [0.0, 0.0, 0.0], upper: [0.146, 0.146, 0.292]}
obstacles:
  - {lower: [0.280, 0.0, 0.0], upper: [0.304, 0.146, 0.048]}
discretisation:
  dx: 0.0053
  support_ratio: 2.5
  weight: gaussian
  derivatives: diffuse
# cfl 0.2, not Eq. 30's 0.12, as in the 2D dam breaks: to 3 s the same front, height and no point
# removed in 3,170 steps instead of 3,748 (docs/validation.md)
time: {end: 3.0, cfl: 0.2}
output:
  colour_by: speed
  stills: [0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.8, 1.0, 1.5, 2.0, 2.5, 3.0]
  camera: {fov: 35.0}
