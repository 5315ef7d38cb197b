# Example 5 of Quan, Lin, Cai, "Output Feedback Tracking Control for a Class of
# Uncertain Systems subject to Unmodeled Dynamics and Delay at Input" (Rohrs'
# example), as fixed by docs/designs.md.
#
#   blocksim run diagrams/rohrs.yaml -o out.csv                  # r = 0.5
#   blocksim run diagrams/rohrs.yaml --variant sine -o out.csv   # r = 0.5 sin(0.2 t)
#   blocksim run diagrams/rohrs.yaml --variant no_H -o out.csv   # H(s) replaced by 1
#
# Structure: two subsystems wired only through u and y.
#
#   r, rd (top-level sources) ---------------------------+
#                                                         v
#   plant (theta, H(s): all the uncertainty) --y--> controller (theta_hat only)
#          ^                                              |
#          +--------------------------u-------------------+
#
# plant:       y(s) = 2/(s+1) * 229/(s^2+30s+229) u(s), written as
#              x' = -(3+theta) x + 2 u_xi, y = x, x(0) = 1, theta = -2,
#              u_xi = H(s) u, H(s) = 229/(s^2+30s+229) (zero initial state).
# controller:  observer      xhat_new' = -(3+theta_hat) xhat_new + 2 u,  d_new = y - xhat_new
#              ASD primary   xhat_p'   = -(3+theta_hat) xhat_p + 2 u_p   (xhat_s = xhat_new - xhat_p)
#              tracking law  u_p = 0.5[(2+theta_hat) xhat_p + r + r' - d_new - d_new']
#              realization   v = C^{-1}(s) u_p = 2 u_p' + u_p
#              input         u = C(s) sat_a(v), C(s) = 1/(2s+1)
#              d_new', u_p': the filter s/(0.1 s + 1), zero initial state.
#
# Choices of designs.md marked "(fixed here)":
#   * a = 1 (the paper does not state a for this example)
#   * horizon t_final = 60 s
#   * references r = 0.5 (default) and r = 0.5 sin(0.2 t) (variant sine), r' analytic
# Every block is linear except the Saturation, so the compiler fuses the rest.
blocksim: 1
name: rohrs
description: >-
  Example 5 (Rohrs' example) of Quan, Lin, Cai: additive-state-decomposition
  output-feedback tracking of an uncertain plant with unmodeled dynamics H(s).

parameters:
  # reference r = r_amp sin(r_w t) + r_bias, r' analytic = r_amp r_w cos(r_w t)
  r_amp: 0            # default: the constant r = 0.5 from t = 0
  r_w: 0.2
  r_bias: 0.5
  theta: -2           # true plant parameter (unknown to the controller)
  theta_hat: 0        # nominal value used by the controller
  a: 1                # saturation level (fixed here: not stated by the paper)
  # unmodeled actuator dynamics H(s) = H_num/H_den (plant only; variant no_H: H = 1)
  H_num: [229]
  H_den: [1, 30, 229]

simulation:
  solver: rk4
  dt: 1.0e-3
  t_final: 60         # (fixed here)

variants:
  sine:
    description: r = 0.5 sin(0.2 t), r' = 0.1 cos(0.2 t) (analytic)
    parameters: {r_amp: 0.5, r_bias: 0}
  no_H:
    description: "without the unmodeled dynamics: H(s) = 1 (the plant is 2/(s+1))"
    parameters: {H_num: [1], H_den: [1]}

blocks:
  # ---- references (top level; they enter the controller only) ----
  r:  {type: Sine, amplitude: r_amp, frequency: r_w, phase: 0, bias: r_bias}
  rd: {type: Sine, amplitude: "r_amp*r_w", frequency: r_w, phase: "pi/2", bias: 0}

  # ---- plant: all the uncertainty (theta, H(s)); input u, output y ----
  plant:
    parameters: {theta: theta, H_num: H_num, H_den: H_den}
    subsystem:
      parameters:
        theta: -2
        x0: 1         # x(0) = 1
        H_num: [229]
        H_den: [1, 30, 229]
      blocks:
        # unmodeled actuator dynamics, zero initial state
        H: {type: TransferFunction, num: H_num, den: H_den}
        # x' = -(3+theta) x + 2 u_xi, y = x
        x: {type: StateSpace, A: "[[-(3 + theta)]]", B: [[2]], C: [[1]], x0: "[x0]"}
      connections:
        - H.out -> x.in
      inports:
        u: H.in
      outports:
        y: x.out

  # ---- controller: sees y, r, r' and the nominal theta_hat only ----
  controller:
    parameters: {theta_hat: theta_hat, a: a}
    subsystem:
      parameters:
        theta_hat: 0
        a: 1
        tau_f: 0.1    # derivative filter s/(tau_f s + 1)
        c_tau: 2      # C(s) = 1/(c_tau s + 1)
        A_nom: "[[-(3 + theta_hat)]]"   # nominal model x' = -(3+theta_hat) x + 2 u
        b_nom: [2]
        c_nom: [1]
      blocks:
        # observer (Theorem 2): xhat_new' = A_nom xhat_new + b u, d_new = y - c^T xhat_new
        obs: {type: Observer, A: A_nom, b: b_nom, c: c_nom}
        # additive state decomposition (Theorem 3): primary model driven by u_p
        asd: {type: ASDSplit, A: A_nom, b: b_nom}
        dd:  {type: Derivative, tau: tau_f}          # d_new'
        # u_p = 0.5 [(2+theta_hat) xhat_p + r + r' - d_new - d_new']
        up_sum: {type: Sum, signs: ["=2 + theta_hat", 1, 1, -1, -1]}
        up:  {type: Gain, K: 0.5}
        dup: {type: Derivative, tau: tau_f}          # u_p'
        # v = C^{-1}(s) u_p = c_tau u_p' + u_p
        v:   {type: Sum, signs: ["=c_tau", 1]}
        sat: {type: Saturation, lower: "-a", upper: a}
        C:   {type: TransferFunction, num: [1], den: "[c_tau, 1]"}
      connections:
        - C.out -> obs.u
        - obs.xhat -> asd.x
        - obs.dhat -> dd.in, up_sum.in4
        - asd.x_p -> up_sum.in1
        - dd.out -> up_sum.in5
        - up_sum.out -> up.in
        - up.out -> asd.u_p, dup.in, v.in2
        - dup.out -> v.in1
        - v.out -> sat.in
        - sat.out -> C.in
      inports:
        y: obs.y
        r: up_sum.in2
        rd: up_sum.in3
      outports:
        u: C.out
        d_new: obs.dhat
        u_p: up.out
        v: v.out

connections:
  - plant.y -> controller.y
  - controller.u -> plant.u
  - r.out -> controller.r
  - rd.out -> controller.rd

signals:
  r: r.out
  y: plant.y
  u: controller.u
  d_new: controller.d_new
  u_p: controller.u_p
  v: controller.v
