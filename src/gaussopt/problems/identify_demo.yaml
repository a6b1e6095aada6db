# identify_demo: identify the road resistance (mu_n, mu_b), the motor constant c and the
# winding resistance R of the default robot from a 12 s log sampled at 100 Hz, and estimate
# the reactions the robot carried along the logged motion (`gaussopt identify identify_demo`).
# The log, identify_demo.csv next to this file, was made by scripts/make_identify_log.py:
# the voltages below driven through the simulator (RK4 at 0.5 ms) with the true values
# mu_n = 5 N s/m, mu_b = 1 N m s, c = 0.05 V s/rad, R = 1 ohm (the seed's default robot),
# sampled every 10 ms, with seeded Gaussian noise of 1 mm on x, y, 2 mrad on psi and
# 0.03 A on i1, i2. The robot below holds the known values and, for the four unknowns,
# the initial guesses.
# Units (SI): as in seed_turn.yaml; noise stds in the unit of their column.

name: identify_demo
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.06, resistance: 1.3, inductance: 0.005}
  resistance: {linear: 3.0, angular: 2.0}   # guesses of mu_n [N s/m], mu_b [N m s]
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
voltages:   # the excitation that the log records (each row holds until the next t)
  - {t: 0.0, U1: 9.5, U2: 10.7}
  - {t: 0.7, U1: 9.1, U2: 7.2}
  - {t: 1.0, U1: 8.2, U2: 2.2}
  - {t: 1.3, U1: 7.8, U2: 3.0}
  - {t: 2.1, U1: 8.2, U2: 5.1}
  - {t: 2.7, U1: 14.9, U2: 7.6}
  - {t: 3.0, U1: 15.2, U2: 12.6}
  - {t: 3.4, U1: 6.8, U2: 10.3}
  - {t: 3.7, U1: 12.0, U2: 15.2}
  - {t: 4.5, U1: 5.8, U2: 11.6}
  - {t: 5.1, U1: 10.6, U2: 6.3}
  - {t: 5.9, U1: 11.8, U2: 10.5}
  - {t: 6.4, U1: 7.5, U2: 3.8}
  - {t: 7.0, U1: 9.4, U2: 15.0}
  - {t: 7.7, U1: 16.7, U2: 10.8}
  - {t: 8.0, U1: 14.6, U2: 12.7}
  - {t: 8.8, U1: 4.8, U2: 11.9}
  - {t: 9.6, U1: 11.9, U2: 9.5}
  - {t: 10.3, U1: 8.6, U2: 1.5}
  - {t: 11.0, U1: 9.5, U2: 1.7}
  - {t: 11.5, U1: 11.8, U2: 11.4}
simulation: {duration: 12.0, dt: 0.0005}   # 0.5 ms: 21 voltage steps against L/R = 5 ms
identify:
  log: identify_demo.csv
  parameters: [robot.resistance.linear, robot.resistance.angular,
               robot.motors.constant, robot.motors.resistance]
  measured: [x, y, psi, i1, i2]
  noise: {x: 0.001, y: 0.001, psi: 0.002, i1: 0.03, i2: 0.03}
  bounds: {robot.motors.constant: [0.01, 0.2]}
  initial_state: free
