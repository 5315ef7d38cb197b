# Cruise control with anti-windup: a car at 20 m/s in 4th gear meets a 6 degree hill.
# Origin: python-control, examples/cruise-control.py (Astrom & Murray, Feedback
# Systems, Example 11.5: the nonlinear vehicle model with engine torque curve, PI
# controller kp = 0.5, ki = 0.1 with back-calculation anti-windup kaw = 2, the road
# slope rising from 0 to 6 deg between t = 5 and 6 s, 70 s). The PI controller is
# built from blocks; the variant `windup` sets kaw = 0 (the book's windup case).
blocksim: 1
name: cruise_control
description: Nonlinear vehicle under PI cruise control with anti-windup on a steep hill.

parameters:
  m: 1600          # vehicle mass [kg]
  g: 9.8
  Cr: 0.01         # rolling friction coefficient
  Cd: 0.32         # aerodynamic drag coefficient
  rho: 1.3         # air density [kg/m^3]
  A: 2.4           # frontal area [m^2]
  alpha: 12        # gear ratio / wheel radius, 4th gear [1/m]
  Tm: 190          # engine torque constant [N m]
  omega_m: 420     # peak engine speed [rad/s]
  beta: 0.4        # engine torque roll-off
  kp: 0.5
  ki: 0.1
  kaw: 2           # anti-windup gain (0: none)
  vref: 20         # set speed [m/s]
  hill: 6*pi/180   # final road slope [rad]
  # the equilibrium on the flat road: throttle u0 holds vref, integrator at u0/ki
  T0: "Tm*(1 - beta*(alpha*vref/omega_m - 1)**2)"
  u0: "(m*g*Cr + 0.5*rho*Cd*A*vref**2)/(alpha*T0)"

variants:
  windup: {description: "no anti-windup (kaw = 0)", parameters: {kaw: 0}}

simulation: {t_final: 70, solver: RK45, rtol: 1.0e-8, atol: 1.0e-10, output_interval: 0.1}

blocks:
  ref:   {type: Constant, value: vref}
  err:   {type: Sum, signs: "+-"}
  p:     {type: Gain, K: kp}
  z:     {type: Integrator, x0: "u0/ki"}
  i:     {type: Gain, K: ki}
  u:     {type: Sum, signs: "++"}
  sat:   {type: Saturation, lower: 0, upper: 1}
  excess: {type: Sum, signs: "+-"}          # sat(u) - u
  aw:    {type: Gain, K: "kaw/ki"}
  zdot:  {type: Sum, signs: "++"}           # z' = e + kaw/ki (sat(u) - u)
  slope:
    type: FromExpression
    expression: "hill*clip(t - 5, 0, 1)"
    breakpoints: [5, 6]
  car:
    type: NonlinearSystem                  # m v' = F(v, u) - Fg - Fr - Fa; y = v
    x0: vref
    inputs: [throttle, slope]              # two named input ports
    f: >-
      (alpha*maximum(Tm*(1 - beta*(alpha*x[0]/omega_m - 1)**2), 0)*clip(throttle[0], 0, 1)
      - m*g*sin(slope[0]) - m*g*Cr*sign(x[0]) - 0.5*rho*Cd*A*abs(x[0])*x[0])/m

connections:
  - ref.out -> err.in1
  - car.out -> err.in2
  - err.out -> p.in, zdot.in1
  - z.out -> i.in
  - p.out -> u.in1
  - i.out -> u.in2
  - u.out -> sat.in, excess.in2, car.throttle
  - sat.out -> excess.in1
  - excess.out -> aw.in
  - aw.out -> zdot.in2
  - zdot.out -> z.in
  - slope.out -> car.slope

signals:
  v: car.out
  u: u.out
  throttle: sat.out
