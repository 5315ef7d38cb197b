blocksim: 1
simulation: {t_final: 1e300, output_interval: 1}
blocks:
  c: {type: Constant, value: 1}
  i: {type: Integrator}
connections:
  - c.out -> i.in
