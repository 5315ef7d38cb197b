blocksim: 1
blocks:
  m: {type: Mux, inputs: 1000000000000}
