blocksim: 1
simulation: {t_final: 1}
blocks:
  c: {type: Constant, value: 1}
  z: {type: UnitDelay, sample_time: 1e-300}
connections:
  - c.out -> z.in
