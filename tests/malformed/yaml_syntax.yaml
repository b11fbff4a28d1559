# expect: malformed YAML
targets: [{name: a, x: 1, y: 2}, {name: b, x: 3
