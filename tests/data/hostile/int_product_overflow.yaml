blocksim: 1
parameters:
  big: "int(1e308) * int(1e308)"
blocks:
  c: {type: Constant, value: big}
