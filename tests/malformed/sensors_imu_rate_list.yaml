# expect: sensors.imu.rate_hz: expected a number, got a list
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
sensors: {imu: {rate_hz: [250]}}
