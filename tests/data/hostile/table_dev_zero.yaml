blocksim: 1
blocks:
  t: {type: FromTable, path: /dev/zero}
