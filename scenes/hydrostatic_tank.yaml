# Water at rest in a 0.4 m x 0.2 m tank: pressure must stay hydrostatic, velocity zero.
name: hydrostatic_tank
dimension: 2
container: {lower: [0.0, 0.0], upper: [0.4, 0.3], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.4, 0.2]}
discretisation:
  dx: 0.01
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
time: {end: 2.0}
output: {colour_by: pressure}
