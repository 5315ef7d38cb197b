blocksim: 1
blocks:
  o: {type: Observer, A: [[0, 1], [0]], b: [0, 1], c: [1, 0]}
