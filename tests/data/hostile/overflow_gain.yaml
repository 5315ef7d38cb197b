blocksim: 1
blocks:
  g: {type: Gain, K: 1e400}
  c: {type: Constant, value: 1}
connections:
  - c.out -> g.in
