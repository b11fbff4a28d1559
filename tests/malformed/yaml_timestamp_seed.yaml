# expect: seed: expected an integer, got date
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
seed: 2024-01-01
