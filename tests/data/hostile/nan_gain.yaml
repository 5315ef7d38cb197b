# A NaN gain.
blocksim: 1
blocks:
  g: {type: Gain, K: .nan}
  c: {type: Constant, value: 1}
connections:
  - c.out -> g.in
