# expect: seed: expected an integer in [0,
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
seed: -1
