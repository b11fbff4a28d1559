# expect: camera.rate_hz: must not exceed recording.rate_hz (50 Hz)
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {rate_hz: 60}
