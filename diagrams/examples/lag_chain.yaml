# A chain of 50 first-order lags driven by a unit step: lag i is 1/(tau_i s + 1)
# with tau_i = tau (1 + i/N), so the chain is the product of 50 transfer functions.
# Origin: the chain (cascade) of lags of issue #11, a scaling example that takes
# 50 block calls and 49 connect calls (or a Python loop) in bdsim or PathSim and
# 50 copied blocks in Simulink. Here one array of blocks and one connection pattern
# (see "Arrays of blocks" in docs/format.md).
blocksim: 1
name: lag_chain
description: 50 first-order lags in series, step response.

parameters:
  N: 50
  tau: 0.02

simulation: {t_final: 4, output_interval: 0.05}

blocks:
  r: {type: Step, time: 0}
  lag[i in 1..N]: {type: TransferFunction, num: [1], den: "[tau*(1 + i/N), 1]"}

connections:
  - r.out -> lag[1].in
  - lag[i].out -> lag[i+1].in  for i in 1..N-1

signals:
  y: lag[N].out
  y10: lag[10].out
