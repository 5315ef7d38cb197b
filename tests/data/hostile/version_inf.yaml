blocksim: .inf
blocks: {}
