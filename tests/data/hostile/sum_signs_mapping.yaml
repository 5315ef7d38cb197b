blocksim: 1
blocks:
  s: {type: Sum, signs: {a: 1}}
