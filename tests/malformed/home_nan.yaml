# expect: home.x: expected a finite number
home: {x: .nan, y: 0}
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
