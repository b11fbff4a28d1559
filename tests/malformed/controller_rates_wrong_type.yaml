# expect: controller.rates: expected a mapping, got an integer
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {rates: 250}
