# expect: duplicate key
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
seed: 1
seed: 2
