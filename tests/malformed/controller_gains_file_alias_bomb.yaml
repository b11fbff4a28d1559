# expect: position.xy.kp: expected a number, got a list
# expect-file: gains_files/alias_bomb.yaml
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains_file: gains_files/alias_bomb.yaml}
