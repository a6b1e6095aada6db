# eight_slip: a figure eight (A = 2 m in 10 s) on a slippery floor (slip_friction mu = 0.3):
# the plan assumes rolling without slip; the wheels spin and the axle skids in the turns.
name: eight_slip
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
  slip_friction: 0.3
initial: {x: 0, y: 0, psi: 0.7853981633974483, V: 0, Omega: 0, i1: 0, i2: 0}
target: {kind: figure_eight, amplitude: 2.0, duration: 10.0, ramp_up: 1.0, ramp_down: 1.0}
optimize:
  intervals: 100
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
control: {kind: lqr, period: 0.05, horizon: 1.0, intervals: 10}
simulation: {dt: 0.001}
seed: 5
