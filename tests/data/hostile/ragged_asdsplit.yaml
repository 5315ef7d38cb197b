blocksim: 1
blocks:
  o: {type: ASDSplit, A: [[0, 1], [0, 0]], b: [[0], [1, 2]], c: [1, 0]}
