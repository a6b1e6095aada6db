# slip_turn: wheel slip. With slip_friction mu > 0 the rolling constraints become
# friction-limited: |traction_k| <= mu N_k and |lateral| <= mu (N1 + N2). On a slippery
# floor (mu = 0.25) the wheels spin for a moment at the 12 V start, and in the sharp turn
# at speed (U1 up to 24 V, U2 reversed to -12 V) the axle skids sideways.

name: slip_turn
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}   # mu_n [N s/m], mu_b [N m s]
  rolling_friction: 0.001                    # delta [m]
  gravity: 9.81
  slip_friction: 0.25
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
voltages:
  - {t: 0.0, U1: 12.0, U2: 12.0}
  - {t: 2.0, U1: 24.0, U2: -12.0}
simulation: {duration: 3.5, dt: 0.001}
