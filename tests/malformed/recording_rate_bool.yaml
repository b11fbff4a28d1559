# expect: recording.rate_hz: expected a number, got a boolean
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
recording: {rate_hz: true}
