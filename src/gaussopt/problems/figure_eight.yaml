# figure_eight: follow a figure eight (the lemniscate of Gerono, x = A sin th,
# y = A sin th cos th, th = 2 pi s) of amplitude A = 2 m in 20 s, from rest.
# The target's progress s(t) ramps up smoothly over the first 2 s (C3), then runs at a
# constant rate. The path starts at its crossing point heading at +45 degrees, so the
# robot starts there, at rest, facing that way.
# Units (SI): lengths [m], times [s], angles [rad], voltages [V], currents [A].

name: figure_eight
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
  degree: 3
  scheme: legendre
  voltage_hold: linear
  voltage_bound: 24.0
  current_bound: 20.0
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0}
