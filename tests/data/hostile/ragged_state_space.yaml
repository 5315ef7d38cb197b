blocksim: 1
blocks:
  p: {type: StateSpace, A: [[0, 1], [-1]], B: [[0], [1]], C: [[1, 0]]}
  c: {type: Constant, value: 1}
connections:
  - c.out -> p.in
