# expect: mission.speed_m_s: expected a number, got a string
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
mission: {speed_m_s: fast}
