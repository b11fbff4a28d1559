# expect: planner.algorithm: expected one of
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
planner: {algorithm: [prim]}
