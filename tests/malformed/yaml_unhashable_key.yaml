# expect: malformed YAML: unhashable
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
? [a, b]
: 1
