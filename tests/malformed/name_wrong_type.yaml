# expect: name: expected a string, got a list
name: [a, b]
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
