# expect: name: expected a string, got bytes
name: !!binary aGVsbG8=
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
