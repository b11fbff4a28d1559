# expect: camera.gimbal_pitch_deg: expected a number in [-90, 30], got -120
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
camera: {gimbal_pitch_deg: -120}
