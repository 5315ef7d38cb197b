blocksim: [1]
blocks: {}
