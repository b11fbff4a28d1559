# expect: malformed YAML: Exceeds the limit
# expect-file: gains_files/too_many_digits.yaml
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
controller: {gains_file: gains_files/too_many_digits.yaml}
