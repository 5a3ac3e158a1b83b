# Dam break against a wall, pressure on the wall (Lobovsky, Botia-Vera, Castellana, Mas-Soler &
# Souto-Iglesias 2014, J. Fluids Struct. 48:407-434, the H = 0.3 m case; data:
# taichi_fpm/cases/data/validation/lobovsky_2014_wall_pressure.csv).  A water column
# L = 0.6 m long and H = 0.3 m high against the left wall of a tank 1.61 m long (5.37 H); the
# surge runs along the floor, hits the right wall at t* = t sqrt(g/H) = 2.4 and runs up it.
# The experiment's tank was 0.6 m high; this one is 1.0 m with an open top, so that the jet
# up the wall falls back inside (an open top is what matters for the first impacts).
# Checks (taichi-fpm validate lobovsky_2014, docs/validation.md): the pressure at the
# experiment's sensors on the right wall, z = 3, 30 and 80 mm (sensors 1, 3, 4; probe columns
# p_0, p_1, p_2), p* = p/(rho g H) against t*: the arrival of the water, the first (impact)
# peak and the plateau over t* 3.2-5.0, and how spiky the simulated signal is.
# dx = 5 mm: 120 x 60 = 7,200 fluid points, H/dx = 60 (coarse runs: --set
# discretisation.dx=0.01, 1,800 points).  To t* = 6 (t = 1.05 s, t* = 6.004): the impact, the
# run-up and the plateau while it falls back, up to the second rise the data show at t* 5.9.
name: lobovsky_2014
dimension: 2
container: {lower: [0.0, 0.0], upper: [1.61, 1.0], open_top: true}
fluid_blocks:
  - {lower: [0.0, 0.0], upper: [0.6, 0.3]}
discretisation:
  dx: 0.005
  support_ratio: 3.0
  weight: gaussian
  derivatives: diffuse
# cfl 0.2, not Eq. 30's 0.12, as in dam_break_2d.yaml: at 10, 5 and 2.5 mm the same arrivals and
# plateaus within 2 points in 1,050 / 1,075 / 1,734 steps instead of 1,051 / 1,414 / 2,832
time: {end: 1.05, cfl: 0.2}
output:
  colour_by: pressure
  stills: [0.3, 0.45, 0.6, 0.8, 1.0]
  # The probes sit on the wall's face (x = 1.61 m, where the wall particles are), at the
  # sensors' heights: pressure_at fits the pressure of the fluid and the wetted wall points
  # within h0 of the point, so a point on the wall reads the wall pressure (the sloshing
  # scenes probe their left wall the same way).  The sensors are 4.5 mm across: a point is
  # a fair model.  Before the water arrives the wall points there are dry and p_k is empty.
  pressure_points: [[1.61, 0.003], [1.61, 0.03], [1.61, 0.08]]
  # 1000 rows/s (dt* = 0.0057) resolve the impact's rise (the experiment's sensor 1 rises in
  # t* 0.07 = 12 ms) where the default 300/s gives 3-4 samples on it.
  probe_fps: 1000
