# expect: camera.width: expected an integer, got a number
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {width: 640.5}
