# expect: targets[1].y: expected a finite number, got nan
targets:
  - {name: a, x: 1, y: 2}
  - {name: b, x: 3, y: .nan}
