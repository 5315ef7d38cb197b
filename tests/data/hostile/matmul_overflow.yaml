blocksim: 1
simulation: {t_final: 1, solver: euler, dt: 0.1}
blocks:
  c: {type: Constant, value: [1e200, 1e200]}
  g: {type: Gain, K: [[1e200, 1e200], [1e200, 1e200]]}
  i: {type: Integrator, x0: [0, 0]}
connections:
  - c.out -> g.in
  - g.out -> i.in
