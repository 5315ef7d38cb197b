blocksim: 1
blocks:
  c: {type: Constant, value: 1}
  s: {type: Saturation, lower: .nan, upper: 1}
connections:
  - c.out -> s.in
