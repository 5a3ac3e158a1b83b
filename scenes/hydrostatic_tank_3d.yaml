# Water at rest in a 0.2 m x 0.1 m x 0.15 m open tank, 0.1 m deep: pressure must stay
# hydrostatic, velocity zero (the 3D counterpart of hydrostatic_tank.yaml; 16,000 fluid).
name: hydrostatic_tank_3d
dimension: 3
container: {lower: [0.0, 0.0, 0.0], upper: [0.2, 0.1, 0.15], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0, 0.0], upper: [0.2, 0.1, 0.1]}
discretisation:
  dx: 0.005
  support_ratio: 2.5
  weight: gaussian
  derivatives: diffuse
time: {end: 1.0}
output: {colour_by: pressure, stills: [1.0]}
