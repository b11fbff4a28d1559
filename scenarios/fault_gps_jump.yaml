# Fault injection (issue 7): a 10 s GPS jump (multipath) of 8 m east and 6 m north on
# the first leg of a short local mission (~45 s simulated). The position filter's gate
# (issue 16) rejects the jumped fixes until its innovation variance, grown in 9 s of dead
# reckoning on the GPS velocity, lets the 10 m in near the jump's end; a 30 m jump of 15 s
# (tests/test_gps_gates.py) is rejected throughout.
name: fault_gps_jump
description: short local mission with a 10 s, 10 m GPS jump
mission: {cruise_altitude_m: 10, speed_m_s: 5, dwell_s: 1}
seed: 1
faults:
  - {type: gps_jump, start_s: 12, end_s: 22, offset_m: [8, 6, 0]}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 40}
  - {name: c, x: 0, y: 40}
