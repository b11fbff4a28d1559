# expect: home: expected a mapping
home: [20, 0]
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
