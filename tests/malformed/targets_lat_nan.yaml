# expect: targets[1].lat: expected a finite number
targets:
  - {name: A, lon: 114.3, lat: 34.8}
  - {name: B, lon: 114.3, lat: .NaN}
