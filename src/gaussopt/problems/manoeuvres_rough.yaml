# manoeuvres_rough: sudden manoeuvres on a rough road. Voltage steps, a reversal and short
# pulses, on an ISO 8608 class C road (a random profile from the standard's displacement
# PSD, wavelengths 0.35 ... 90 m). Wheel 1 is the right-hand wheel (U1 > U2 turns left).

name: manoeuvres_rough
robot:
  platform: {mass: 60.0, yaw_inertia: 4.0, com_offset: 0.15, wheelbase: 0.60}
  wheels:   {half_track: 0.25, radius: 0.08, mass: 1.5, spin_inertia: 0.005, yaw_inertia: 0.0}
  motors:   {gear_ratio: 20.0, constant: 0.05, resistance: 1.0, inductance: 0.005}
  resistance: {linear: 5.0, angular: 1.0}   # mu_n [N s/m], mu_b [N m s]
  rolling_friction: 0.001                    # delta [m]
  gravity: 9.81
initial: {x: 0, y: 0, psi: 0, V: 0, Omega: 0, i1: 0, i2: 0}
voltages:
  - {t: 0.0, U1: 12.0, U2: 12.0}    # accelerate
  - {t: 1.5, U1: 18.0, U2: 4.0}     # sudden left turn
  - {t: 2.0, U1: 12.0, U2: 12.0}
  - {t: 2.5, U1: -12.0, U2: -12.0}  # sudden reversal
  - {t: 3.5, U1: 24.0, U2: 24.0}    # short pulse
  - {t: 3.6, U1: 0.0, U2: 0.0}      # coast
  - {t: 4.5, U1: 6.0, U2: 18.0}     # right turn
simulation: {duration: 6.0, dt: 0.0005}   # a finer step for the violent pulses
disturbances:
  road:
    suspension: {stiffness: 2.0e5, damping: 2.0e3}
    kind: iso8608
    class: C
    length: 30.0
seed: 11
