# expect: targets[0].x: expected a number, got a boolean
targets:
  - {name: a, x: yes, y: 2}
  - {name: b, x: 3, y: 4}
