# expect: planner.start: expected a target name
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
planner: {endpoints: closed, start: [a]}
