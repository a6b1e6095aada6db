# lane_small: a smaller robot than the shipped problems' (35 kg, 12 cm wheels, 15:1 gears)
# changing lane by 0.8 m over 3 m in 5 s, without disturbances, rolling friction 0 (the
# tests integrate eq. 14 for it by scipy). The tests vary its noise, bound and timing.
name: lane_small
robot:
  platform: {mass: 35.0, yaw_inertia: 1.5, com_offset: 0.05, wheelbase: 0.40}
  wheels:   {half_track: 0.20, radius: 0.06, mass: 1.0, spin_inertia: 0.002, yaw_inertia: 0.0}
  motors:   {gear_ratio: 15.0, constant: 0.04, resistance: 0.8, inductance: 0.004}
  resistance: {linear: 4.0, angular: 0.6}
  rolling_friction: 0.0
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
target: {kind: lane_change, offset: 0.8, length: 3.0, transition: 1.5, duration: 5.0, ramp_up: 1.0, ramp_down: 1.0}
optimize:
  intervals: 50
  voltage_bound: 24.0
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
control: {kind: lqr, period: 0.05, horizon: 1.0, intervals: 10}
simulation: {dt: 0.001}
seed: 2
