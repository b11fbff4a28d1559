# expect: planner.endpoints: expected one of
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
planner: {endpoints: {closed: true}}
