# Fault injection (issue 7): rotor 0 (front-right) loses 30 % of its thrust 12 s after
# power-on, in the cruise of a short local mission; the controller is not told.
name: fault_motor_loss
description: short local mission, one motor at 70 % thrust from 12 s
mission: {cruise_altitude_m: 10, speed_m_s: 5, dwell_s: 1}
seed: 1
faults:
  - {type: motor_loss, start_s: 12, rotor: 0, thrust_fraction: 0.7}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 40}
  - {name: c, x: 0, y: 40}
