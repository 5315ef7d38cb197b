blocksim: 1
simulation: {t_final: 2}
blocks:
  p: {type: Pulse, period: 1e-12}
  i: {type: Integrator}
connections:
  - p.out -> i.in
