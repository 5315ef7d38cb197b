blocksim: 1
# a dt left over from a fixed-step solver does not size an adaptive run's log
simulation: {solver: RK45, dt: 1e-3, t_final: 1e300}
blocks:
  x: {type: Integrator, x0: 1}
  v: {type: Integrator}
  k: {type: Gain, K: -1}
connections:
  - v.out -> x.in
  - x.out -> k.in
  - k.out -> v.in
