# expect: wind.gusts: expected a list of gusts, got an integer
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
wind: {gusts: 3}
