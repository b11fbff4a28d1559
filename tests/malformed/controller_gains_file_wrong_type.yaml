# expect: controller.gains_file: expected a file name
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains_file: [a.yaml]}
