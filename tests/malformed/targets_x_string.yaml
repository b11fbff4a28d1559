# expect: targets[1].x: expected a number, got a string
targets:
  - {name: a, x: 1, y: 2}
  - {name: b, x: '3', y: 4}
