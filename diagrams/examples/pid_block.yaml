# The loop of pid_second_order.yaml with blocksim's PID block: parallel form
# Kp + Ki/s + Kd N s/(s + N), N = 1/tau_d (the same controller as the Gain, Integrator,
# Derivative and Sum there), error e = r - y formed inside the block.
# Origin: PathSim, examples/example_pid.py (its PID block; Kp = 1.5, Ki = 0.5, Kd = 0.1,
# f_max = 10 rad/s, set point 0 -> 1 at 20 s -> 0.5 at 60 s, 100 s; plant 0.4/s),
# with the actuator lag 1/(0.5 s + 1) of pid_second_order.yaml.
blocksim: 1
name: pid_block
description: Set-point steps through the PID block into 0.4 / (s (0.5 s + 1)).

parameters:
  Kp: 1.5
  Ki: 0.5
  Kd: 0.1
  tau_d: 0.1       # derivative filter time constant [s]
  K: 0.4           # plant gain
  T_act: 0.5       # actuator lag [s]

simulation: {t_final: 100, solver: RK45, rtol: 1.0e-9, atol: 1.0e-11, output_interval: 0.1}

blocks:
  up:    {type: Step, time: 20, final: 1}
  down:  {type: Step, time: 60, final: -0.5}
  sp:    {type: Sum, signs: "++"}
  pid:   {type: PID, Kp: Kp, Ki: Ki, Kd: Kd, N: 1/tau_d}
  plant: {type: TransferFunction, num: "[K]", den: "[T_act, 1, 0]"}

connections:
  - up.out -> sp.in1
  - down.out -> sp.in2
  - sp.out -> pid.r
  - plant.out -> pid.y
  - pid.u -> plant.in

signals:
  r: sp.out
  y: plant.out
  u: pid.u
