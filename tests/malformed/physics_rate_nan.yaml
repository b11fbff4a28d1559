# expect: physics.rate_hz: expected a finite number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
physics: {rate_hz: .nan}
