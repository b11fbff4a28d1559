# expect: faults[0].offset_m[2]: expected a finite number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
faults: [{type: gps_jump, start_s: 5, end_s: 9, offset_m: [1, 2, .nan]}]
