# expect: wind.speed_m_s: expected a number, got a mapping
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
wind: {speed_m_s: {}}
