# expect: wind: expected a mapping, got a number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
wind: 5.0
