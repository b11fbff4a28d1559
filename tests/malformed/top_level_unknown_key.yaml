# expect: mision: unknown key
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
mision: {speed_m_s: 3}
