# Fault injection (issue 7): a 1-cos gust of 12 m/s peak from the north (3 s) in the
# cruise of a short local mission, over a 3 m/s mean wind from the west.
name: fault_gust
description: short local mission with a 12 m/s gust
mission: {cruise_altitude_m: 10, speed_m_s: 5, dwell_s: 1}
seed: 1
wind:
  speed_m_s: 3
  from_deg: 270
  gusts:
    - {start_s: 12, duration_s: 3, speed_m_s: 12, from_deg: 0}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 40}
  - {name: c, x: 0, y: 40}
