blocksim: 1
blocks:
  s: {type: Sine}
  d: {type: Delay, delay: 0.1, buffer: 1e15}
connections:
  - s.out -> d.in
