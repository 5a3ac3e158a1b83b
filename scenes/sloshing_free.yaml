# Free sloshing: the model tank at rest with the surface initially the first mode,
# y = 0.249 m + a cos(pi x / 0.465 m), a = 2.5 mm (1 % of the depth).  Linear theory,
# w^2 = g k tanh(k h) with k = pi / L, gives a period of 0.7995 s; the centre of mass
# (probe centroid_x) and the wall gauges oscillate with it.
name: sloshing_free
dimension: 2
container: {lower: [0.0, 0.0], upper: [0.465, 0.30], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.465, 0.249], surface_amplitude: 0.0025}
discretisation:
  dx: 0.00244
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
time: {end: 4.0}
output:
  colour_by: speed
  gauges: [0.01, 0.455]
