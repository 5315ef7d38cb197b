blocksim: 1
blocks:
  f: {type: Function, expression: "u", width: 1000000000000}
  c: {type: Constant, value: 1}
connections:
  - c.out -> f.in
