blocksim: 1
simulation: {t_final: 1}
blocks:
  s: {type: Sine}
  d: {type: Delay, delay: 1e-300}
connections:
  - s.out -> d.in
