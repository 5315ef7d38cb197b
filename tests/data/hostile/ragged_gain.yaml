blocksim: 1
blocks:
  c: {type: Constant, value: [1, 2]}
  g: {type: Gain, K: [[1, 2], [3]]}
connections:
  - c.out -> g.in
