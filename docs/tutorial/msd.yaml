# file: msd.yaml
blocksim: 1
name: msd_pi
description: Mass-spring-damper positioned by a PI controller through a limited, delayed actuator.
parameters:
  m: 1.0                          # mass, kg
  c: 2.0                          # damping, N s/m
  k: 4.0                          # stiffness, N/m
  kp: 6.0                         # proportional gain, N/m
  ki: 4.0                         # integral gain, N/(m s)
  x_ref: 1.0                      # set point, m
  f_max: 5.0                      # actuator force limit, N
  tau: 0.05                       # actuator delay, s
simulation:
  t_final: 20
  solver: rk4                     # fixed step: see step 4
  dt: 0.005
  output_interval: 0.01
blocks:
  ref: {type: Step, time: 0.5, final: x_ref}
  err: {type: Sum, signs: "+-"}
  pi: {type: TransferFunction, num: "[kp, ki]", den: [1, 0]}
  act:
    subsystem: actuator.yaml
    parameters: {f_max: f_max, tau: tau}
  plant: {type: TransferFunction, num: [1], den: "[m, c, k]"}
connections:
  - ref.out -> err.in1
  - err.out -> pi.in
  - pi.out -> act.command
  - act.force -> plant.in
  - plant.out -> err.in2
signals:
  x: plant.out
  command: pi.out
  force: act.force
variants:
  heavy:
    description: twice the mass
    parameters: {m: 2.0}
  laggy:
    description: a four times slower actuator
    parameters: {tau: 0.2}
  long:
    description: a longer run, to see slow cases settle
    simulation: {t_final: 40}
