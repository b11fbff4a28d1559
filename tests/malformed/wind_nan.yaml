# expect: wind.from_deg: expected a finite number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
wind: {speed_m_s: 3, from_deg: .nan}
