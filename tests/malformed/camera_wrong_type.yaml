# expect: camera: expected a mapping, got a list
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: [640, 480]
