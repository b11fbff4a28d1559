# expect: recording.path: expected a file name, got an integer
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
recording: {path: 5}
