# track_rough: closed-loop tracking (gaussopt track) of a figure eight (A = 2 m, 20 s, from
# rest to rest) over a road of random bumps (1 cm +- 3 mm every 1 m +- 0.3 m, eq. 17), with
# a 25 kg payload dropped on the platform at t = 8 s, 0.35 m ahead of A and 0.15 m to the
# left of the axis (mode: drop, a plastic impact). The plan is the optimize solve for the
# nominal robot (no road, no payload); the controller re-plans from the measured state
# every 50 ms by MPC on the nominal model, and knows neither the road nor the payload nor
# the seed. The plan's open-loop voltages are run under the same realisation beside it.
# Units (SI): lengths [m], times [s], angles [rad], voltages [V], currents [A].

name: track_rough
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0.7853981633974483, V: 0, Omega: 0, i1: 0, i2: 0}
target:
  kind: figure_eight
  amplitude: 2.0
  duration: 20.0
  ramp_up: 2.0
  ramp_down: 2.0
optimize:
  intervals: 100
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
control:
  kind: mpc            # mpc | lqr | open_loop
  period: 0.05         # [s]; the voltages are ramped (continuous, linear over each period)
  horizon: 1.0         # [s]
  intervals: 10
  delay: 0.0           # [s]
  noise: {x: 0.0, y: 0.0, psi: 0.0, V: 0.0, Omega: 0.0, i1: 0.0, i2: 0.0}
simulation: {dt: 0.001}   # the duration follows from the plan
disturbances:
  road:
    suspension: {stiffness: 2.0e5, damping: 2.0e3}
    kind: bumps
    amplitude: {mean: 0.01, std: 0.003}
    spacing: {mean: 1.0, std: 0.3}
    width: 0.2
    length: 30.0
  payload: {mass: 25.0, time: 8.0, position: [0.35, 0.15], mode: drop}
seed: 11
