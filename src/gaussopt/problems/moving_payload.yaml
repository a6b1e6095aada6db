# moving_payload: a 20 kg payload slides on the platform along a prescribed path while the
# robot drives: from above A to 0.4 m ahead and back every 2 s. The payload is a body of the
# Gauss QP with a rheonomic (time-dependent) constraint; its reaction (the force the
# platform exerts on it, RP_x, RP_y, and the moment MP) is reported like any other, and the
# work of the mechanism that moves it (E_drive) enters the energy balance.
# from, to: [x1, y1] in the platform frame from A [m]; period [s]; mass [kg].

name: moving_payload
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
  - {t: 2.0, U1: 12.0, U2: 6.0}
simulation: {duration: 5.0, dt: 0.001}
disturbances:
  moving_payload: {mass: 20.0, from: [0.0, 0.0], to: [0.4, 0.0], period: 2.0}
