"""Discrete-time blocks: outputs held between sample hits.

Every one also computes a batch of ``M`` runs at once (``batched``): the held
outputs and discrete states are then rows, ``(M, width)``; the initial values,
a discrete integrator's gain and limits and a discrete system's matrices may
differ between the runs (matrices that differ are stacked, ``(M, rows, cols)``,
and applied run by run in one ``matmul``).
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import REQUIRED, Block, Param, register, run_rows
from .checks import as_float, as_positive, as_proper_tf, as_state_space, as_vector, show_value
from .linear import tf_to_ss

__all__ = ["ZeroOrderHold", "UnitDelay", "DiscreteTransferFunction", "DiscreteStateSpace",
           "DiscreteIntegrator"]


def _sample_time(block):
    ts = as_positive("sample_time", block.params["sample_time"])
    offset = as_float("offset", block.params["offset"])
    if offset < 0:
        raise block.param_error("offset", f"must be >= 0, got {offset}")
    return ts, offset


class _Held:
    """Per-run memory of a discrete block: held output and discrete state (in a
    batch, one row per run; ``values``: the runs' parameters, see :func:`_per_run`)."""

    __slots__ = ("y", "x", "values")

    def __init__(self, y, x, values=None):
        self.y = y
        self.x = x
        self.values = values


def _mv(matrix, v):
    """``matrix @ v[m]`` for every row ``m`` of ``v`` (``matrix`` shared, ``(rows, cols)``,
    or one per run, ``(M, rows, cols)``): ``(M, rows)``, each row bit for bit the
    single run's product."""
    return np.matmul(matrix, v[:, :, None])[:, :, 0]


def _per_run(runs, names):
    """The attributes ``names`` of the runs: one array where every run has the same
    value, else the runs' values stacked, ``(M, ...)``."""
    out = {}
    for n in names:
        first = np.asarray(getattr(runs[0], n), dtype=float)
        if all(np.array_equal(np.asarray(getattr(r, n), dtype=float), first) for r in runs[1:]):
            out[n] = first
        else:
            out[n] = np.array([np.asarray(getattr(r, n), dtype=float) for r in runs])
    return out


@register
class ZeroOrderHold(Block):
    """Sample the input at ``offset + k * sample_time`` and hold it.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    sample_time : float
        Period in s, > 0.
    offset : float
        Time of the first hit in s, >= 0.
    initial : float or array_like
        Output before the first hit.

    Feedthrough
    -----------
    ``in -> out`` (the output at a hit is the input at that instant).
    """

    batched = True
    batch_varying = ("initial",)

    parameters = (
        Param("sample_time", 1.0, "period, s", "number"),
        Param("offset", 0.0, "first sample time, s", "number"),
        Param("initial", 0.0, "output before the first hit", "vector"),
    )

    def setup(self):
        self.sample_time = _sample_time(self)
        self.initial = as_vector("initial", self.params["initial"])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def start(self, t0):
        w = self.outputs["out"]
        return _Held(np.broadcast_to(self.initial, (w,)).astype(float), None)

    def start_batch(self, t0, runs):
        return _Held(run_rows(runs, "initial", self.outputs["out"]), None)

    def on_sample(self, t, tick, u, work):
        work.y[:] = u[0]

    def output(self, t, x, u, y, work):
        y[0][:] = work.y

    def kernel(self, k):
        return _held_kernel(self, k, {"sample": lambda i: k.u("in", i)})

    def kernel_pack(self, work, room):
        return (work.y,)


def _held_kernel(block, k, passes, rows=None):
    """Numba kernel of a block whose output is its held sample ``memory(0)``.

    ``passes``: pass -> function of row ``i`` giving the source assigned to
    ``memory(0)[i]`` (``"sample"``) or ``memory(1)[i]`` (``"update"``);
    ``rows`` the length of each (default: the output width).
    """
    if k.dialect != "numba" or (k.what != "output" and k.what not in passes):
        return False
    held = k.memory(0)
    w = block.outputs["out"]
    if k.what == "output":
        for i in range(w):
            k.line(f"{k.y('out', i)} = {held}[{i}]")
        return True
    n = (rows or {}).get(k.what, w)
    target = held if k.what == "sample" else k.memory(1)
    values = [passes[k.what](i) for i in range(n)]
    tmp = [k.local("v") for _ in range(n)]
    for v, src in zip(tmp, values):      # all rows from the old values, then stored
        k.line(f"{v} = {src}")
    for i, v in enumerate(tmp):
        k.line(f"{target}[{i}] = {v}")
    return True


@register
class UnitDelay(Block):
    """Delay the input by one sample: ``y[k] = u[k-1]``, ``y[0] = initial``.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    sample_time : float
        Period in s, > 0.
    offset : float
        Time of the first hit in s, >= 0.
    initial : float or array_like
        Output until the second hit.

    Feedthrough
    -----------
    None.
    """

    parameters = ZeroOrderHold.parameters
    batched = True
    batch_varying = ("initial",)

    def setup(self):
        self.sample_time = _sample_time(self)
        self.initial = as_vector("initial", self.params["initial"])
        self.declare_ports(inputs=["in"], outputs=["out"])
        self.set_feedthrough(())

    def start(self, t0):
        w = self.outputs["out"]
        x = np.broadcast_to(self.initial, (w,)).astype(float)
        return _Held(x.copy(), x)

    def start_batch(self, t0, runs):
        x = run_rows(runs, "initial", self.outputs["out"])
        return _Held(x.copy(), x)

    def on_sample(self, t, tick, u, work):
        work.y[:] = work.x

    def on_update(self, t, tick, u, work):
        work.x[:] = u[0]

    def output(self, t, x, u, y, work):
        y[0][:] = work.y

    def kernel(self, k):
        mem = k.memory(1) if k.dialect == "numba" else None
        return _held_kernel(self, k, {"sample": lambda i: f"{mem}[{i}]",
                                      "update": lambda i: k.u("in", i)})

    def kernel_pack(self, work, room):
        return (work.y, work.x)


class _DiscreteLinear(Block):
    """``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]`` at each hit.

    At hit ``k`` (time ``offset + k * sample_time``) ``on_sample`` computes
    ``y[k]`` from the state and the current input, the output holds it until
    the next hit, and ``on_update`` advances the state once every output of
    the hit is known. Before the first hit the output is ``C x0``.
    """

    _SAMPLE_PARAMS = (
        Param("sample_time", 1.0, "period, s (> 0)", "number"),
        Param("offset", 0.0, "first sample time, s (>= 0)", "number"),
    )

    def set_discrete_model(self, A, B, C, D, x0):
        self.A, self.B, self.C, self.D = A, B, C, D
        self.x0_discrete = x0
        self.sample_time = _sample_time(self)
        self.declare_ports(inputs={"in": B.shape[1]}, outputs={"out": C.shape[0]})
        self._direct = bool(np.any(D != 0))
        self.set_feedthrough([("in", "out")] if self._direct else ())

    batched = True

    def start(self, t0):
        x = self.x0_discrete.copy()
        return _Held(self.C @ x if x.size else np.zeros(self.C.shape[0]), x)

    def batch_compatible(self, runs):
        # (the matrices' shapes and the feedthrough are the plan's)
        return all(r.A.shape == self.A.shape and r.B.shape == self.B.shape
                   and r.C.shape == self.C.shape and r._direct == self._direct
                   for r in runs)

    def start_batch(self, t0, runs):
        x = np.array([r.x0_discrete for r in runs], dtype=float).reshape(
            len(runs), self.A.shape[0])
        work = _Held(None, x, _per_run(runs, ("A", "B", "C", "D")))
        work.y = _mv(work.values["C"], x) if x.shape[1] else np.zeros((len(runs),
                                                                         self.C.shape[0]))
        return work

    def on_sample(self, t, tick, u, work):
        # Without feedthrough the input may not be current yet: leave it out.
        if work.values is not None:
            mats = work.values
            y = _mv(mats["C"], work.x) if work.x.shape[1] else np.zeros(work.y.shape)
            if self._direct:
                y += _mv(mats["D"], u[0])
            work.y[:] = y
            return
        y = self.C @ work.x if work.x.size else np.zeros(self.C.shape[0])
        if self._direct:
            y += self.D @ u[0]
        work.y[:] = y

    def on_update(self, t, tick, u, work):
        if work.values is not None:
            if work.x.shape[1]:
                mats = work.values
                work.x[:] = _mv(mats["A"], work.x) + _mv(mats["B"], u[0])
        elif work.x.size:
            work.x[:] = self.A @ work.x + self.B @ u[0]

    def output(self, t, x, u, y, work):
        y[0][:] = work.y

    #: Largest ``A`` (entries) written out as scalar code.
    KERNEL_ENTRIES = 400

    def kernel(self, k):
        n, m, p = self.A.shape[0], self.B.shape[1], self.C.shape[0]
        if k.dialect != "numba":
            return False
        if n * n > self.KERNEL_ENTRIES:
            k.fail(f"{n} discrete states (more than {self.KERNEL_ENTRIES} entries of A)")
        xd = k.memory(1)
        A, B, C, D = (k.param(M.reshape(-1)) if M.size else [] for M in
                      (self.A, self.B, self.C, self.D))

        def row(M, cols, r, src):
            terms = [f"{M[r * cols + c]} * {src(c)}" for c in range(cols)]
            return " + ".join(terms) if terms else "0.0"

        def sample(r):
            y = row(C, n, r, lambda c: f"{xd}[{c}]")
            return y + (" + " + row(D, m, r, lambda c: k.u("in", c)) if self._direct else "")

        def update(r):
            return row(A, n, r, lambda c: f"{xd}[{c}]") + " + " + \
                row(B, m, r, lambda c: k.u("in", c))

        return _held_kernel(self, k, {"sample": sample, "update": update},
                            rows={"sample": p, "update": n})

    def kernel_pack(self, work, room):
        return (work.y, work.x)


@register
class DiscreteTransferFunction(_DiscreteLinear):
    """SISO discrete transfer function ``num(z)/den(z)``, sampled and held.

    Ports
    -----
    in : width 1.
    out : width 1.

    Parameters
    ----------
    num : array_like
        Numerator coefficients, descending powers of ``z``. Required.
    den : array_like
        Denominator coefficients, descending powers of ``z``; ``den[0] != 0``,
        and proper: ``len(num) <= len(den)`` after leading zeros of ``num``
        are dropped. Required.
    sample_time : float
        Period ``Ts`` in s, > 0. Default 1.
    offset : float
        Time of the first hit in s, >= 0. Default 0.

    States
    ------
    ``len(den) - 1`` discrete states (controllable canonical form, as
    ``scipy.signal.tf2ss``), zero initial state; no continuous states.

    Feedthrough
    -----------
    ``in -> out`` only when biproper (``len(num) == len(den)``).

    Notes
    -----
    With ``n = len(den) - 1`` and ``num`` padded with leading zeros to
    length ``n + 1``, the output at hit ``k`` (time ``offset + k * Ts``) is
    ``y[k] = (sum_i num[i] u[k-i] - sum_{i>=1} den[i] y[k-i]) / den[0]``
    with ``u``, ``y`` zero before the first hit (``scipy.signal.dlsim``'s
    convention). It is held until the next hit (Simulink's Discrete Transfer
    Fcn); before the first hit the output is 0.
    """

    batch_varying = ("num", "den")

    parameters = (
        Param("num", REQUIRED, "numerator, descending powers of z", "vector"),
        Param("den", REQUIRED, "denominator, descending powers of z", "vector"),
    ) + _DiscreteLinear._SAMPLE_PARAMS

    def setup(self):
        num, den = as_proper_tf(self.params["num"], self.params["den"])
        self.num, self.den = num, den
        A, B, C, D = tf_to_ss(num, den)
        self.set_discrete_model(A, B, C, D, np.zeros(A.shape[0]))


@register
class DiscreteStateSpace(_DiscreteLinear):
    """Discrete state-space system, sampled and held.

    Ports
    -----
    in : width ``B.shape[1]``.
    out : width ``C.shape[0]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix. Required.
    B : array_like, shape (n, m)
        Input matrix. Required.
    C : array_like, shape (p, n)
        Output matrix. Required.
    D : array_like, shape (p, m)
        Feedthrough matrix. Default zeros.
    x0 : array_like, shape (n,)
        Initial discrete state; a scalar is broadcast. Default zeros.
    sample_time : float
        Period ``Ts`` in s, > 0. Default 1.
    offset : float
        Time of the first hit in s, >= 0. Default 0.

    States
    ------
    ``n`` discrete states; no continuous states.

    Feedthrough
    -----------
    ``in -> out`` when ``D`` has a non-zero entry.

    Notes
    -----
    At hit ``k`` (time ``offset + k * Ts``): ``y[k] = C x[k] + D u[k]``, then
    ``x[k+1] = A x[k] + B u[k]``, ``x[0] = x0`` (``scipy.signal.dlsim``'s
    recursion). The output is held until the next hit (Simulink's Discrete
    State-Space); before the first hit it is ``C x0``.
    """

    batch_varying = ("A", "B", "C", "D", "x0")

    parameters = (
        Param("A", REQUIRED, "state matrix (n, n)", "matrix"),
        Param("B", REQUIRED, "input matrix (n, m)", "matrix"),
        Param("C", REQUIRED, "output matrix (p, n)", "matrix"),
        Param("D", 0.0, "feedthrough matrix (p, m)", "matrix"),
        Param("x0", 0.0, "initial state (n,)", "vector"),
    ) + _DiscreteLinear._SAMPLE_PARAMS

    def setup(self):
        A, B, C, D, x0 = as_state_space(*(self.params[k] for k in ("A", "B", "C", "D", "x0")))
        self.set_discrete_model(A, B, C, D, x0)


_METHODS = ("forward_euler", "backward_euler", "trapezoidal")


@register
class DiscreteIntegrator(Block):
    """Discrete-time integrator (Simulink's Discrete-Time Integrator), elementwise.

    Ports
    -----
    in : any width ``w``.
    out : width ``w``.

    Parameters
    ----------
    method : str, default "forward_euler"
        ``"forward_euler"``, ``"backward_euler"`` or ``"trapezoidal"``.
    gain : float, default 1
        Gain ``K`` applied to the input (1/s units of the integral).
    x0 : float or array_like, default 0
        Initial state (unit of ``in`` times s); a scalar is broadcast. Must
        lie within ``[lower, upper]``.
    lower, upper : float or array_like, default -inf, +inf
        Limits of the state and output, ``lower <= upper``.
    sample_time : float, default 1
        Period ``T`` in s, > 0.
    offset : float, default 0
        Time of the first hit in s, >= 0.

    States
    ------
    ``w`` discrete states ``x``, starting at ``x0``; no continuous states.

    Feedthrough
    -----------
    None for ``forward_euler``; ``in -> out`` for the other two methods.

    Notes
    -----
    At hit ``k`` with input ``u[k]`` (``clip`` to the limits applied to
    every assignment):

    - forward Euler: ``y[k] = x[k]``, ``x[k+1] = x[k] + K T u[k]``, i.e.
      ``K T / (z - 1)``;
    - backward Euler: ``y[k] = x[k] + K T u[k]``, ``x[k+1] = y[k]``, i.e.
      ``K T z / (z - 1)``;
    - trapezoidal: ``y[k] = x[k] + K T u[k] / 2``,
      ``x[k+1] = y[k] + K T u[k] / 2``, i.e. ``(K T / 2) (z + 1) / (z - 1)``;

    with ``x[0] = x0``. The output is held between hits; before the first
    hit it is ``x0``.
    """

    parameters = (
        Param("method", "forward_euler", "forward_euler, backward_euler or trapezoidal", "str"),
        Param("gain", 1.0, "gain K on the input", "number"),
        Param("x0", 0.0, "initial state", "vector"),
        Param("lower", -np.inf, "lower limit (-inf: none)", "vector"),
        Param("upper", np.inf, "upper limit (+inf: none)", "vector"),
        Param("sample_time", 1.0, "period, s (> 0)", "number"),
        Param("offset", 0.0, "first sample time, s (>= 0)", "number"),
    )

    def setup(self):
        method = self.params["method"]
        if method not in _METHODS:
            raise self.param_error("method", f"expected one of {_METHODS}, got {method!r}")
        self.method = method
        self.gain = as_float("gain", self.params["gain"])
        self.x0_param = as_vector("x0", self.params["x0"])
        lo = as_vector("lower", self.params["lower"], finite=False)
        hi = as_vector("upper", self.params["upper"], finite=False)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise self.param_error("lower" if np.any(np.isnan(lo)) else "upper",
                                   "must not be NaN")
        if np.any(lo > hi):
            raise self.param_error("lower", f"lower ({show_value(lo)}) > upper ({show_value(hi)})")
        self.lower_param, self.upper_param = lo, hi
        self.sample_time = _sample_time(self)
        sizes = {a.size for a in (self.x0_param, lo, hi) if a.size > 1}
        if len(sizes) > 1:
            raise self.param_error("x0", "x0, lower and upper must have equal widths or be "
                                   "scalars")
        w = sizes.pop() if sizes else None
        self.declare_ports(inputs={"in": w}, outputs={"out": w})
        self.set_feedthrough(() if method == "forward_euler" else [("in", "out")])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        vals = []
        for name, a in (("x0", self.x0_param), ("lower", self.lower_param),
                        ("upper", self.upper_param)):
            if a.size not in (1, w):
                raise DiagramError(f"parameter {name!r} has {a.size} elements, the input has "
                                   f"width {w}", port="in")
            vals.append(np.broadcast_to(a, (w,)).astype(float))
        x0, self.lower, self.upper = vals
        if np.any(x0 < self.lower) or np.any(x0 > self.upper):
            raise self.param_error("x0", f"initial state {show_value(x0)} is outside the "
                                   f"limits [{show_value(self.lower)}, {show_value(self.upper)}]")
        self.x_init = x0

    batched = True
    batch_varying = ("gain", "x0", "lower", "upper")

    def start(self, t0):
        # the held output and the state: rows of one array (numba's kernel packs it)
        both = np.tile(self.x_init, (2, 1))
        return _Held(both[0], both[1])

    def start_batch(self, t0, runs):
        w = self.outputs["out"]
        x = run_rows(runs, "x_init", w)
        kt = np.array([[r.gain * r.sample_time[0]] for r in runs])
        return _Held(x.copy(), x, {"lower": run_rows(runs, "lower", w),
                                   "upper": run_rows(runs, "upper", w), "kt": kt})

    def _gain_limits(self, work):
        """``K T``, ``lower`` and ``upper``: the runs' rows in a batch."""
        if work.values is not None:
            v = work.values
            return v["kt"], v["lower"], v["upper"]
        return self.gain * self.sample_time[0], self.lower, self.upper

    def on_sample(self, t, tick, u, work):
        kt, lo, hi = self._gain_limits(work)
        if self.method == "forward_euler":
            work.y[:] = work.x
        elif self.method == "backward_euler":
            work.y[:] = np.clip(work.x + kt * u[0], lo, hi)
        else:
            work.y[:] = np.clip(work.x + 0.5 * kt * u[0], lo, hi)

    def on_update(self, t, tick, u, work):
        kt, lo, hi = self._gain_limits(work)
        if self.method == "forward_euler":
            work.x[:] = np.clip(work.x + kt * u[0], lo, hi)
        elif self.method == "backward_euler":
            work.x[:] = work.y
        else:
            work.x[:] = np.clip(work.y + 0.5 * kt * u[0], lo, hi)

    def output(self, t, x, u, y, work):
        y[0][:] = work.y

    def kernel(self, k):
        # numba: one packed array, row 0 the held output, row 1 the state
        if k.dialect != "numba" or k.what not in ("output", "sample", "update"):
            return False
        w = self.outputs["out"]
        mem = k.memory(0)
        if k.what == "output":
            for i in range(w):
                k.line(f"{k.y('out', i)} = {mem}[0, {i}]")
            return True
        kt = k.param(self.gain * self.sample_time[0])
        los, his = k.param(self.lower), k.param(self.upper)

        def clip(i, src):       # np.clip: a NaN passes through
            v = k.local("v")
            k.line(f"{v} = {src}")
            return (f"{v} if {v} != {v} else ({los[i]} if {v} < {los[i]} else "
                    f"({his[i]} if {v} > {his[i]} else {v}))")

        y, x = (lambda i: f"{mem}[0, {i}]"), (lambda i: f"{mem}[1, {i}]")
        forward, backward = self.method == "forward_euler", self.method == "backward_euler"
        values = []
        for i in range(w):
            u = k.u("in", i)
            if k.what == "sample":
                src = x(i) if forward else clip(i, f"{x(i)} + {kt} * {u}") if backward \
                    else clip(i, f"{x(i)} + 0.5 * {kt} * {u}")
            else:
                src = clip(i, f"{x(i)} + {kt} * {u}") if forward else y(i) if backward \
                    else clip(i, f"{y(i)} + 0.5 * {kt} * {u}")
            v = k.local("n")
            k.line(f"{v} = {src}")
            values.append(v)
        row = 0 if k.what == "sample" else 1
        for i, v in enumerate(values):       # all rows from the old values, then stored
            k.line(f"{mem}[{row}, {i}] = {v}")
        return True

    def kernel_pack(self, work, room):
        return (work.y.base,)
