# expect: mission.cruise_altitude_m: expected a finite number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
mission: {cruise_altitude_m: .nan}
