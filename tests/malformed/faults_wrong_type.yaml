# expect: faults: expected a list of faults, got a mapping
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
faults: {type: gps_jump}
