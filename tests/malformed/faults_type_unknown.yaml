# expect: faults[0].type: expected one of: gps_jump, imu_bias_step, motor_loss; got 'lightning'
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
faults: [{type: lightning, start_s: 5}]
