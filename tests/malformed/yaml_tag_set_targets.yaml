# expect: targets: expected a list of targets, got set
targets: !!set {a, b}
