# expect: camera.zoom: unknown key; expected one of: enabled, width, height, fov_deg, gimbal_pitch_deg, rate_hz, jpeg_quality
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {zoom: 2}
