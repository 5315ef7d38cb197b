# A set-point step through a rate limiter into a first-order lag 1/(tau s + 1).
# Origin: Simulink's Rate Limiter block (Discontinuities library), the classic
# Step -> Rate Limiter -> Transfer Fcn setup: the step up at 0.5 s becomes a ramp
# at the rising rate (1/s, ending at 1.5 s exactly), the step down at 5 s a ramp at
# the falling rate (-0.5/s, ending at 7 s). The lag's response to the piecewise-
# linear input is in closed form, segment by segment.
blocksim: 1
name: rate_limiter
description: Set-point steps, slew-rate limited, into a first-order lag.

parameters:
  rise: 1          # rising slew rate [1/s]
  fall: -0.5       # falling slew rate [1/s]
  tau: 1           # lag time constant [s]

simulation: {t_final: 10, solver: RK45, rtol: 1.0e-9, atol: 1.0e-12, output_interval: 0.05}

blocks:
  up:    {type: Step, time: 0.5, final: 1}
  down:  {type: Step, time: 5, final: -1}
  sp:    {type: Sum, signs: "++"}
  rl:    {type: RateLimiter, rising: rise, falling: fall}
  lag:   {type: TransferFunction, num: "[1]", den: "[tau, 1]"}

connections:
  - up.out -> sp.in1
  - down.out -> sp.in2
  - sp.out -> rl.in
  - rl.out -> lag.in

signals:
  r: sp.out
  v: rl.out
  y: lag.out
