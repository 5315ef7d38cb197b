blocksim: 1
blocks:
  c: {type: Constant, value: "zeros(5000)"}
  g: {type: Gain, K: 2}
  h: {type: Gain, K: 3}
  k: {type: Gain, K: 4}
connections:
  - c.out -> g.in
  - g.out -> h.in
  - h.out -> k.in
