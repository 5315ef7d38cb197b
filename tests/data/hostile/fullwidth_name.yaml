blocksim: 1
parameters:
  k: 2
blocks:
  g: {type: Gain, K: "ｋ"}
  c: {type: Constant, value: 1}
connections:
  - c.out -> g.in
