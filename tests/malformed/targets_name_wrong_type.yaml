# expect: targets[1].name: expected a string, got a list
targets:
  - {name: a, x: 1, y: 2}
  - {name: [b], x: 3, y: 4}
