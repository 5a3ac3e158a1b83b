# 2D dam break (Koshizuka & Oka 1996; paper Sec. 3.1.1): open square tank 0.584 m, water column
# L = 0.146 m wide and 2L high against the left wall, ~5,900 fluid particles.
name: dam_break_2d
dimension: 2
container: {lower: [0.0, 0.0], upper: [0.584, 0.584], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.146, 0.292]}
discretisation:
  dx: 0.0027
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
# cfl 0.2, not Eq. 30's 0.12: the same fronts, heights and cloud measures in two thirds of the steps
# (three draws at each factor, docs/validation.md; 0.24 threw a splash over the left wall in one)
time: {end: 2.0, cfl: 0.2}
output: {colour_by: speed, stills: [0.1, 0.2, 0.4, 0.6, 0.8]}
