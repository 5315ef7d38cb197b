blocksim: 1
# an oscillator to t = 1e300, every accepted step logged: nothing bounds the
# adaptive steps before the run, so the count is forecast once they settle
simulation: {solver: RK45, t_final: 1e300}
blocks:
  x: {type: Integrator, x0: 1}
  v: {type: Integrator}
  k: {type: Gain, K: -1}
connections:
  - v.out -> x.in
  - x.out -> k.in
  - k.out -> v.in
