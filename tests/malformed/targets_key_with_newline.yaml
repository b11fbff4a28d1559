# expect: targets[0].q\nr: unknown key
targets:
  - {name: a, x: 1, y: 2, "q\nr": 3}
  - {name: b, x: 3, y: 4}
