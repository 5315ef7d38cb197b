blocksim: 1
blocks:
  c: {type: Constant, value: "ℯ"}
