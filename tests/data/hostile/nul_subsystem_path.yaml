blocksim: 1
blocks:
  s: {subsystem: "sub\0.yaml"}
