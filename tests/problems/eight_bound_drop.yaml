# eight_bound_drop: a figure eight at speed (A = 2 m in 12 s) whose plan reaches the 20 V
# voltage bound, with a 40 kg payload dropped on the platform at t = 3 s. The plan is made
# for the nominal robot; the extra load needs voltage the bound does not leave.
name: eight_bound_drop
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0.7853981633974483, V: 0, Omega: 0, i1: 0, i2: 0}
target: {kind: figure_eight, amplitude: 2.0, duration: 12.0, ramp_up: 1.0, ramp_down: 1.0}
optimize:
  intervals: 120
  voltage_bound: 20.0
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
control: {kind: lqr, period: 0.05, horizon: 1.0, intervals: 10}
simulation: {dt: 0.001}
disturbances:
  payload: {mass: 40.0, time: 3.0, position: [0.35, 0.15], mode: drop}
seed: 3
