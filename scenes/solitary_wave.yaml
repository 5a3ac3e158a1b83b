# Solitary-wave run-up (paper Sec. 3.2): a 2.25 m x 0.45 m tank with still water d = 0.15 m
# deep; a piston paddle at x = 0 (Goring's method, Eqs. 32-36) makes a wave of height H that
# runs up the vertical wall at x = 2.25 m.  ~10,300 fluid particles.  H/d is motions[0].height_ratio:
#   taichi-fpm run scenes/solitary_wave.yaml --set motions[0].height_ratio=0.4
name: solitary_wave
dimension: 2
container: {lower: [-0.06, 0.0], upper: [2.25, 0.45], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [2.25, 0.15]}
obstacles:
  - {lower: [-0.06, 0.0], upper: [0.0, 0.45]}     # the paddle, 0.06 m thick, full height
motions:
  - {moves: obstacle 0, type: piston_solitary, height_ratio: 0.3, depth: 0.15}
discretisation:
  dx: 0.0057
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
time: {end: 4.0}
output:
  colour_by: speed
  gauges: [0.8, 1.0, 1.2]
  runup: true
  resolution: [1600, 480]
