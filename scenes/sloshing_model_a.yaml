# Sloshing, model A (paper Sec. 3.3; docs/method.md §6, §7.5): a 0.465 m x 0.30 m tank, water 0.249 m
# deep (83 %, first-mode period 0.80 s by linear theory), swayed as x(t) = A(t) sin(2 pi t/T),
# A ramped from 0 to 0.05 m over the first two periods, T = 1.1 s.  The pressure at point O on
# the left wall, 0.235 m above the floor, is probe p_0.  ~19,500 fluid particles.
# Stills at 0.02T, 0.17T, 0.35T, 0.50T of the fifth period (t = 4T + ...): the paper's Fig. 16
# shows travelling waves, a hydraulic jump and splashing at these phases, which the first
# period (still in the ramp, |x| < 3 mm) cannot have; the paper does not say which period.
name: sloshing_model_a
dimension: 2
container: {lower: [0.0, 0.0], upper: [0.465, 0.30], open_top: false}   # closed: the water reaches the roof
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.465, 0.249]}
motions:
  - {moves: tank, type: sway, amplitude: 0.05, period: 1.1, ramp_periods: 2}
discretisation:
  dx: 0.00244
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
time: {end: 11.0}
output:
  colour_by: pressure
  pressure_points: [[0.0, 0.235]]
  gauges: [0.01, 0.455]
  stills: [4.422, 4.587, 4.785, 4.95]
