# expect: targets[1].lon: expected a number in [-180, 180], got 200
targets:
  - {name: A, lon: 114.3, lat: 34.8}
  - {name: B, lon: 200, lat: 34.8}
