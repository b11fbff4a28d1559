# expect: sensors.gps.pos_white_std_h_m: expected a finite number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
sensors: {gps: {pos_white_std_h_m: .nan}}
