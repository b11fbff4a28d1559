# expect: controller.gains.rate.roll_pitch.kp
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains: {rate: {roll_pitch: {kp: high}}}}
