# expect: targets[0]: expected a mapping
targets: [1, 2]
