# expect: seed: expected an integer, got a number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
seed: .nan
