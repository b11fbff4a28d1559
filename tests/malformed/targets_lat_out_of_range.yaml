# expect: targets[0].lat: expected a number in [-90, 90], got -91
targets:
  - {name: A, lon: 114.3, lat: -91}
  - {name: B, lon: 114.3, lat: 34.8}
