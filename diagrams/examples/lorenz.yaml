# Lorenz attractor: x' = sigma (y - x), y' = x (rho - z) - y, z' = x y - beta z.
# Origin: PathSim, examples/examples_odes/example_lorenz.py (sigma = 10, rho = 28,
# beta = 8/3, start at (1, 1, 1); three Integrators and twelve Amplifier, Adder,
# Multiplier and Constant blocks). Here one Function block per derivative, with
# named input ports; the expressions see the diagram parameters directly.
blocksim: 1
name: lorenz
description: The Lorenz system as three integrators and three expression blocks.

parameters:
  sigma: 10
  rho: 28
  beta: 8/3

simulation: {t_final: 10, solver: DOP853, rtol: 1.0e-11, atol: 1.0e-12, output_interval: 0.01}

blocks:
  x:  {type: Integrator, x0: 1}
  y:  {type: Integrator, x0: 1}
  z:  {type: Integrator, x0: 1}
  dx: {type: Function, inputs: [x, y], expression: "sigma*(y - x)"}
  dy: {type: Function, inputs: [x, y, z], expression: "x*(rho - z) - y"}
  dz: {type: Function, inputs: [x, y, z], expression: "x*y - beta*z"}

connections:
  - x.out -> dx.x, dy.x, dz.x
  - y.out -> dx.y, dy.y, dz.y
  - z.out -> dy.z, dz.z
  - dx.out -> x.in
  - dy.out -> y.in
  - dz.out -> z.in

signals:
  x: x.out
  y: y.out
  z: z.out
