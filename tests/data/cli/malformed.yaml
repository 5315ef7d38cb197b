blocksim: 1
blocks: [a
