# expect: camera.fov_deg: expected a finite number, got nan
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {fov_deg: .nan}
