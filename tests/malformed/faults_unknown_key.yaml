# expect: faults[0].rotr: unknown key
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
faults: [{type: motor_loss, start_s: 5, rotr: 1}]
