# expect: controller.gains.position.xy.ki
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains: {position: {xy: {ki: .nan}}}}
