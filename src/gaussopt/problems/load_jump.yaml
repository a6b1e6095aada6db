# load_jump: the seed's Fig. 4b. The default robot accelerates from rest at 12 V / 12 V
# for 5 s; at t = 2 s a 30 kg payload lands on the platform 0.15 m ahead of A (above C1).
# mode: continuous keeps the velocities continuous, and the acceleration drops at once:
# this is what the paper's figure shows ("after the mass was added, the acceleration
# became slow"). mode: drop would add a plastic impact: a payload with no horizontal
# velocity sticks, and the speed jumps down by the momentum balance.
# payload: mass [kg], time [s], position [x1, y1] in the platform frame from A [m].

name: load_jump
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
  payload: {mass: 30.0, time: 2.0, position: [0.15, 0.0], mode: continuous}
