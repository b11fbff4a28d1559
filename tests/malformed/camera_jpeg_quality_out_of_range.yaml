# expect: camera.jpeg_quality: expected an integer in [1, 95], got 100
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {jpeg_quality: 100}
