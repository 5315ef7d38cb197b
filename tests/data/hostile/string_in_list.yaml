blocksim: 1
blocks:
  c: {type: Constant, value: [1, "abc"]}
