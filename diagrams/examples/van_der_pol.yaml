# Van der Pol oscillator: x'' - lambda (1 - x^2) x' + x = 0, a limit cycle.
# Origin: bdsim, examples/vanderpol.py (lambda = 0.3, both integrators start at 1,
# T = 20 s; one two-input FUNCTION block closes the loop). Here the Function block
# has two named input ports, x and y, and reads the parameter lam directly.
blocksim: 1
name: van_der_pol
description: Van der Pol oscillator, two integrators and one two-input function.

parameters:
  lam: 0.3         # nonlinear damping lambda

simulation: {t_final: 20, solver: RK45, rtol: 1.0e-9, atol: 1.0e-11, output_interval: 0.05}

blocks:
  x: {type: Integrator, x0: 1}                 # x' = y
  y: {type: Integrator, x0: 1}                 # y' = -x + lambda (1 - x^2) y
  f:
    type: Function
    inputs: [x, y]
    expression: "-x + lam*(1 - x**2)*y"

connections:
  - x.out -> f.x
  - y.out -> x.in, f.y
  - f.out -> y.in

signals:
  x: x.out
  y: y.out
