# file: actuator.yaml
blocksim: 1
name: actuator
description: Force actuator with a limited range and a transport delay.
parameters:
  f_max: 10.0                     # force limit, N
  tau: 0.0                        # delay, s
blocks:
  sat: {type: Saturation, lower: "-f_max", upper: f_max}
  delay: {type: Delay, delay: tau}
connections:
  - sat.out -> delay.in
inports:
  command: sat.in
outports:
  force: delay.out
