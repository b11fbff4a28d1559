# expect: targets[0].x: expected a finite number, got -inf
targets:
  - {name: a, x: -.inf, y: 2}
  - {name: b, x: 3, y: 4}
