# lane_change: a quick lane change at about 1.4 m/s, 1.5 m to the left over 3 m, from
# rest to rest along a 12 m run, with the no-skid condition imposed at every collocation
# point: the ground's lateral force on the axle (the multiplier of the lateral rolling
# row of the step QP) stays within mu (N1 + N2) with mu = 0.3. The lateral move is a C3
# smoothstep; the target's progress ramps up and down smoothly over 2 s.
# Units (SI): lengths [m], times [s], angles [rad], voltages [V], currents [A].

name: lane_change
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}
  rolling_friction: 0.001
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
target:
  kind: lane_change
  offset: 1.5
  length: 12.0
  transition: 3.0
  duration: 10.0
  ramp_up: 2.0
  ramp_down: 2.0
optimize:
  intervals: 80
  degree: 3
  scheme: legendre
  voltage_bound: 24.0
  current_bound: 20.0
  weights: {tracking: 100.0, effort: 0.0001}
  final: {V: 0.0, Omega: 0.0, psi: 0.0}
  lateral_friction: 0.3
