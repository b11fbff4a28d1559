# expect: exceeded maximum nesting depth
# expect-file: gains_files/deep.yaml
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains_file: gains_files/deep.yaml}
