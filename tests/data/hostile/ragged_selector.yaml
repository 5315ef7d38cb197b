blocksim: 1
blocks:
  c: {type: Constant, value: [1, 2, 3]}
  s: {type: Selector, indices: [[0, 1], [2]]}
connections:
  - c.out -> s.in
