blocksim: 1
blocks:
  g: {type: Gain, K: null}
  c: {type: Constant, value: 1}
connections:
  - c.out -> g.in
