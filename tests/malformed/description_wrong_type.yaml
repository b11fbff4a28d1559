# expect: description: expected a string, got a mapping
description: {a: 1}
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
