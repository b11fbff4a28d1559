# expect: malformed YAML
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
seed: !!python/object/apply:os.system ["echo pwned"]
