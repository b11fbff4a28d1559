# expect: targets[1].h: expected a number in [-11000, 100000]
targets:
  - {name: A, lon: 114.3, lat: 34.8}
  - {name: B, lon: 114.3, lat: 34.8, h: 1.0e+6}
