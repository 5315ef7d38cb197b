blocksim: 1
simulation: {solver: rk4, dt: 1e-300, t_final: 1}
blocks:
  c: {type: Constant, value: 1}
  i: {type: Integrator}
connections:
  - c.out -> i.in
