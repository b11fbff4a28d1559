# expect: camera.enabled: expected true or false, got a string
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {enabled: "yes"}
