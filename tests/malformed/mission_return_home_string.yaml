# expect: mission.return_home: expected true or false, got a string
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
mission: {return_home: 'no'}
