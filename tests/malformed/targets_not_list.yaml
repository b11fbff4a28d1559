# expect: targets: expected a list of targets, got a mapping
targets: {a: {x: 1, y: 2}, b: {x: 2, y: 3}}
