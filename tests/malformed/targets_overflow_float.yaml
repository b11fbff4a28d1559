# expect: targets[1].x: expected a finite number
targets:
  - {name: a, x: 1, y: 2}
  - {name: b, x: 1.0e+400, y: 4}
