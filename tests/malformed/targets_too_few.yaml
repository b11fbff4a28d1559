# expect: targets: expected at least 2 targets, got 1
targets: [{name: a, x: 1, y: 2}]
