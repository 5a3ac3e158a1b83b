# 2D dam break with an obstacle 0.024 m wide and 0.048 m high mid-base (Koshizuka et al. 1995;
# docs/method.md §7.2): the same tank and column as dam_break_2d.yaml.
name: dam_break_2d_obstacle
dimension: 2
container: {lower: [0.0, 0.0], upper: [0.584, 0.584], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.146, 0.292]}
obstacles:
  - {lower: [0.280, 0.0], upper: [0.304, 0.048]}
discretisation:
  dx: 0.0027
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
time: {end: 2.0}
output: {colour_by: speed, stills: [0.1, 0.2, 0.4, 0.6, 0.8]}
