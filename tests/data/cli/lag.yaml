# A first-order lag beside a unity-feedback loop around a small subsystem.
blocksim: 1
name: lag
description: Step into a lag and into a loop around an integrating plant.
parameters:
  tau: 0.5
  k: 2.0
simulation:
  t_final: 1.0
blocks:
  r: {type: Step, time: 0.1}
  lag: {type: TransferFunction, num: [k], den: [tau, 1]}
  e: {type: Sum, signs: "+-"}
  plant:
    subsystem:
      inports: {u: H.in}
      outports: {y: G.out}
      blocks:
        H: {type: Gain, K: 3.0}
        G: {type: Integrator}
      connections:
        - H.out -> G.in
  zoh: {type: ZeroOrderHold, sample_time: 0.1}
connections:
  - r.out -> e.in1, lag.in
  - plant.y -> e.in2
  - e.out -> plant.u
  - lag.out -> zoh.in
signals:
  r: r.out
  y: plant.y
  g: lag.out
  u: zoh.out
variants:
  slow:
    description: a ten times slower lag
    parameters: {tau: 5.0}
  strong:
    description: a larger lag gain
    parameters: {k: 4.0}
