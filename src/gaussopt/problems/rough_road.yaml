# rough_road: the seed's Fig. 4a. The default robot accelerates at 12 V / 12 V over a road
# with bumps of random height (1 cm +- 3 mm) every 1 m +- 0.3 m (0.2 m long). The body
# moves vertically on its suspension (eq. 17: stiffness c [N/m] and damping alpha
# [N s/m], named apart from the motor constant); the suspension force changes the normal
# loads and with them the rolling-friction bounds (eq. 16). seed: the random road.

name: rough_road
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}   # mu_n [N s/m], mu_b [N m s]
  rolling_friction: 0.001                    # delta [m]
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
voltages:
  - {t: 0.0, U1: 12.0, U2: 12.0}
simulation: {duration: 5.0, dt: 0.001}
disturbances:
  road:
    suspension: {stiffness: 2.0e5, damping: 2.0e3}
    kind: bumps
    amplitude: {mean: 0.01, std: 0.003}
    spacing: {mean: 1.0, std: 0.3}
    width: 0.2
    length: 20.0
seed: 7
