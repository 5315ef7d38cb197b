# sqrt(0.3 - t) becomes NaN after t = 0.3: the run stops with an error there.
blocksim: 1
name: nan
simulation: {t_final: 1.0, solver: rk4, dt: 0.01}
blocks:
  src: {type: FromExpression, expression: "sqrt(0.3 - t)"}
  g: {type: Integrator}
connections:
  - src.out -> g.in
signals:
  x: src.out
  y: g.out
