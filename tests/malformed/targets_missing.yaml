# expect: targets: missing
name: no_targets
