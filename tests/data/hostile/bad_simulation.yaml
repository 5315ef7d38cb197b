blocksim: 1
simulation: {solver: euler}
blocks:
  c: {type: Constant, value: 1}
  i: {type: Integrator}
connections:
  - c.out -> i.in
