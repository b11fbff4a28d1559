# expect: expected a mapping with a 'targets' list
- {name: a, x: 1, y: 2}
- {name: b, x: 3, y: 4}
