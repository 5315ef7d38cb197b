blocksim: 1
blocks:
  m: {type: Mux, inputs: abc}
