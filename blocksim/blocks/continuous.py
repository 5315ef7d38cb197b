"""Continuous-time blocks: linear systems, integrators, filters, delays, ODEs."""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError, ParameterError
from .base import REQUIRED, Block, Param, register, run_rows
from .checks import as_int, as_positive, as_proper_tf, as_state_space, as_vector, show_value
from .expressions import (Definitions, SystemFunction, batch_constants, constants_match,
                          parse_constants)
from .linear import LinearBlock, tf_to_ss
from .lti import system_ss, system_tf

__all__ = ["TransferFunction", "StateSpace", "Integrator", "Derivative", "NonlinearSystem"]


@register
class TransferFunction(LinearBlock):
    """SISO transfer function ``num(s)/den(s)``.

    Ports
    -----
    in : width 1.
    out : width 1.

    Parameters
    ----------
    num : array_like
        Numerator coefficients, descending powers of ``s``. Required unless
        ``system`` is given.
    den : array_like
        Denominator coefficients, descending powers; ``den[0] != 0``,
        ``len(num) <= len(den)`` after leading zeros of ``num`` are dropped.
        Required unless ``system`` is given.
    system : object, optional
        Instead of ``num``/``den`` (Python API): a SISO continuous-time
        python-control ``TransferFunction``/``StateSpace`` or scipy.signal
        ``lti``.

    States
    ------
    ``len(den) - 1`` states of the controllable canonical form, zero initial
    state.

    Feedthrough
    -----------
    ``in -> out`` only when biproper (``len(num) == len(den)``).
    """

    parameters = (
        Param("num", None, "numerator, descending powers of s", "vector"),
        Param("den", None, "denominator, descending powers of s", "vector"),
        Param("system", None, "instead of num/den: a python-control or scipy.signal "
              "SISO system (Python API)", "any"),
    )

    def setup(self):
        num, den = _given(self, ("num", "den"), system_tf)
        num, den = as_proper_tf(num, den)
        self.num, self.den = num, den
        self.declare_ports(inputs={"in": 1}, outputs={"out": 1})
        self.set_model(*tf_to_ss(num, den))


@register
class StateSpace(LinearBlock):
    """Linear state-space system ``x' = A x + B u``, ``y = C x + D u``.

    Ports
    -----
    in : width ``B.shape[1]``.
    out : width ``C.shape[0]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Required unless ``system`` is given (as are ``B`` and ``C``).
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    D : array_like, shape (p, m), default zeros
    x0 : array_like, shape (n,), default zeros
    system : object, optional
        Instead of ``A``/``B``/``C``/``D`` (Python API): a continuous-time
        python-control ``StateSpace``/``TransferFunction`` or scipy.signal
        ``lti``.

    Feedthrough
    -----------
    ``in -> out`` when ``D`` has a non-zero entry.
    """

    parameters = (
        Param("A", None, "state matrix (n, n)", "matrix"),
        Param("B", None, "input matrix (n, m)", "matrix"),
        Param("C", None, "output matrix (p, n)", "matrix"),
        Param("D", 0.0, "feedthrough matrix (p, m)", "matrix"),
        Param("x0", 0.0, "initial state (n,)", "vector"),
        Param("system", None, "instead of A/B/C/D: a python-control or scipy.signal "
              "system (Python API)", "any"),
    )

    def setup(self):
        if self.params["system"] is not None:
            D = self.params["D"]
            if not (np.isscalar(D) and D == 0):
                raise self.param_error("D", "give either system or A, B, C, D")
            A, B, C, D = _given(self, ("A", "B", "C"), system_ss)
        else:
            A, B, C = _given(self, ("A", "B", "C"), None)
            D = self.params["D"]
        A, B, C, D, x0 = as_state_space(A, B, C, D, self.params["x0"])
        self.declare_ports(inputs={"in": B.shape[1]}, outputs={"out": C.shape[0]})
        self.set_model(A, B, C, D, x0)



def _given(block, names, from_system):
    """The values of ``names``, or those read from the ``system`` parameter."""
    values = [block.params[n] for n in names]
    system = block.params.get("system")
    if system is not None:
        given = [n for n, v in zip(names, values) if v is not None]
        if given:
            raise block.param_error(given[0], f"give either system or {', '.join(names)}")
        try:
            return from_system(system)
        except ParameterError as err:
            raise block.param_error("system", err.message) from None
    for n, v in zip(names, values):
        if v is None:
            doc = next(p.doc for p in block.parameters if p.name == n)
            raise block.param_error(n, f"{block.type_name} needs this parameter ({doc})")
    return values


_RESET_DIRECTIONS = {"none": None, "rising": 1, "falling": -1, "either": 0}
_RESET_TO = ("x0", "input")


@register
class Integrator(LinearBlock):
    """Integrator ``y = x``, ``x' = u``, with optional limits and an external reset.

    Ports
    -----
    in : any width ``w``.
    reset : width 1 or ``w`` (only with ``reset`` other than ``"none"``).
        The trigger signal: a crossing of zero in the chosen direction resets
        the state.
    x_reset : width ``w`` or 1 (only with ``reset_to: input``). The state
        taken at a reset.
    out : width ``w``.

    Parameters
    ----------
    x0 : float or array_like, default 0
        Initial state (unit of ``in`` times s); a scalar is broadcast to the
        width. Must lie within ``[lower, upper]``.
    lower, upper : float or array_like, default -inf, +inf
        Limits of the state, elementwise; scalars broadcast; ``lower <= upper``.
    reset : str, default "none"
        ``"rising"`` (the trigger goes from ``<= 0`` to ``> 0``),
        ``"falling"`` (from ``> 0`` to ``<= 0``), ``"either"``, or ``"none"``
        (Simulink's External reset).
    reset_to : str, default "x0"
        The state after a reset: ``"x0"`` or ``"input"`` (the value on
        port ``x_reset`` just before the reset).

    States
    ------
    ``w`` states, the integrals, starting at ``x0``.

    Feedthrough
    -----------
    None: the output is the state; ``reset`` and ``x_reset`` act only at
    reset instants, with their values from just before, so
    ``Gain(-e)`` of the output into ``x_reset`` is no algebraic loop.

    Notes
    -----
    Without limits or reset the block is linear and the compiler may fuse it.
    With limits, each element has a mode: free (``x' = u``) or held at a
    limit (``x' = 0``). It is held when the state reaches a limit with the
    input pushing outwards, and freed when the input turns inwards; both
    instants are located as zero crossings, and on reaching a limit the state
    is set exactly to it. The output is the state, clipped to the limits.

    A reset is an event: the trigger's crossing is located, the state jumps
    to ``x0`` or ``x_reset`` (clipped to the limits) and the solver restarts.
    Events piling up (a ball coming to rest) stop the run as Zeno behaviour.
    """

    parameters = (
        Param("x0", 0.0, "initial state", "vector"),
        Param("lower", -np.inf, "lower limit of the state (-inf: none)", "vector"),
        Param("upper", np.inf, "upper limit of the state (+inf: none)", "vector"),
        Param("reset", "none", "reset when the trigger crosses zero: none, rising, "
              "falling or either", "str"),
        Param("reset_to", "x0", "state after a reset: x0 or input (port x_reset)", "str"),
    )

    def setup(self):
        self.x0_param = as_vector("x0", self.params["x0"])
        lo = as_vector("lower", self.params["lower"], finite=False)
        hi = as_vector("upper", self.params["upper"], finite=False)
        if np.any(np.isnan(lo)):
            raise self.param_error("lower", "must not be NaN")
        if np.any(np.isnan(hi)):
            raise self.param_error("upper", "must not be NaN")
        sizes = {a.size for a in (self.x0_param, lo, hi) if a.size > 1}
        if len(sizes) > 1:
            raise self.param_error("x0", "x0, lower and upper must have equal widths or be "
                                   f"scalars, got sizes {self.x0_param.size}, {lo.size}, "
                                   f"{hi.size}")
        if np.any(lo > hi):
            raise self.param_error("lower", f"lower ({show_value(lo)}) > upper ({show_value(hi)})")
        reset, reset_to = self.params["reset"], self.params["reset_to"]
        if reset not in _RESET_DIRECTIONS:
            raise self.param_error("reset", f"expected one of {tuple(_RESET_DIRECTIONS)}, "
                                   f"got {reset!r}")
        if reset_to not in _RESET_TO:
            raise self.param_error("reset_to", f"expected one of {_RESET_TO}, got {reset_to!r}")
        self.direction = _RESET_DIRECTIONS[reset]
        self.resets = self.direction is not None
        self.reset_input = self.resets and reset_to == "input"
        self.lower_param, self.upper_param = lo, hi
        self.limited = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
        w = sizes.pop() if sizes else None
        inputs = {"in": w}
        if self.resets:
            inputs["reset"] = None
            if self.reset_input:
                inputs["x_reset"] = None
        self.declare_ports(inputs=inputs, outputs={"out": w})
        self.set_feedthrough([])

    def output_widths(self, in_widths):
        return {"out": self.declared_outputs["out"] or in_widths.get("in")}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        if in_widths["in"] != w:
            raise DiagramError(f"width {in_widths['in']} does not match the state's width {w}",
                               port="in")
        for port in ("reset", "x_reset"):
            if port in in_widths and in_widths[port] not in (1, w):
                raise DiagramError(f"width {in_widths[port]} must be 1 or the state's width "
                                   f"{w}", port=port)
        x0, lo, hi = (a if a.size == w else np.full(w, a[0])
                      for a in (self.x0_param, self.lower_param, self.upper_param))
        if x0.size != w:
            raise DiagramError(f"x0 has {self.x0_param.size} elements, input width is {w}",
                               port="in")
        self.n_triggers = in_widths.get("reset", 0) if self.resets else 0
        if self.limited or self.resets:
            if np.any(x0 < lo) or np.any(x0 > hi):
                raise self.param_error("x0", f"initial state {show_value(x0)} is outside the "
                                       f"limits [{show_value(lo)}, {show_value(hi)}]")
            self.lower, self.upper = lo, hi
            self._model = None
            self.batched = True
            self.n_states = w
            self.x0 = x0.astype(float)
            self.n_witnesses = (2 * w if self.limited else 0) + self.n_triggers
            if self.n_triggers:
                dirs = np.zeros(self.n_witnesses, dtype=int)
                dirs[self.n_witnesses - self.n_triggers:] = self.direction
                self.witness_directions = dirs
            return
        eye = np.eye(w)
        self.set_model(np.zeros((w, w)), eye, eye, np.zeros((w, w)), x0)

    def linear_model(self):
        return None if (self.limited or self.resets) else self._model

    #: (a limited or resettable integrator is batched, see configure: each run's
    #: limits and initial state, its resets per run)
    batch_varying = ("x0", "lower", "upper")

    def batch_compatible(self, runs):
        return all(r.limited == self.limited for r in runs)

    def start(self, t0):
        if not (self.limited or self.resets):
            return None
        return _IntegratorModes(self.n_states, self.n_triggers)

    def start_batch(self, t0, runs):
        m = len(runs)
        work = _IntegratorModes((m, self.n_states), (m, self.n_triggers))
        work.limits = tuple(run_rows(runs, n, self.n_states) for n in ("lower", "upper"))
        work.x0 = np.array([r.x0 for r in runs], dtype=float)
        return work

    def _limits(self, work):
        return (self.lower, self.upper) if work.limits is None else work.limits

    def witness(self, t, x, u, work, w):
        n = self.n_states
        if self.limited:
            lo, hi = self._limits(work)
            m, v = work.m, u[0]
            # w[:n]: free -> reaching upper; held -> input turning inwards
            w[..., :n] = np.where(m == 0, x - hi, np.where(m > 0, -v, v))
            w[..., n:2 * n] = np.where(m == 0, lo - x, -1.0)
        if self.n_triggers:
            w[..., w.shape[-1] - self.n_triggers:] = u[1]

    def update_mode(self, t, x, u, work):
        reset = False
        if self.n_triggers:
            active = u[1] > 0
            if work.started:
                if self.direction > 0:
                    fire = active & ~work.trigger
                elif self.direction < 0:
                    fire = ~active & work.trigger
                else:
                    fire = active != work.trigger
                if fire.any():
                    new = u[2] if self.reset_input else (
                        self.x0 if work.x0 is None else work.x0)
                    if fire.ndim == 2:      # a batch: the runs whose trigger fired
                        work.reset_runs = np.flatnonzero(fire.any(axis=1)).tolist()
                    fire = np.broadcast_to(fire, x.shape)
                    x[fire] = np.broadcast_to(new, x.shape)[fire]
                    reset = "reset"
            work.trigger[:] = active
            work.started = True
        if self.limited:
            lo, hi = self._limits(work)
            v, m = u[0], work.m
            out = np.clip(x, lo, hi)
            if np.any(out != x):
                x[:] = out
                reset = reset or True
            hit_hi = (x >= hi) & ((m > 0) | (v > 0) | (x > hi))
            hit_lo = (x <= lo) & ((m < 0) | (v < 0) | (x < lo))
            new = np.where(hit_hi & ~((m > 0) & (v < 0)), 1,
                           np.where(hit_lo & ~((m < 0) & (v > 0)), -1, 0))
            m[:] = new
        return reset

    def output(self, t, x, u, y, work):
        if self.limited:
            lo, hi = self._limits(work)
            np.clip(x, lo, hi, out=y[0])
        else:
            y[0][:] = x

    def derivative(self, t, x, u, dx, work):
        if work is None:
            dx[:] = u[0]
        else:
            np.copyto(dx, np.where(work.m == 0, u[0], 0.0))

    def kernel(self, k):
        n = self.outputs["out"]
        moded = self.limited or self.resets
        if k.what == "output":
            if self.limited:
                los, his = k.param(self.lower), k.param(self.upper)
            for i in range(n):
                x = k.x(i)
                k.line(f"{k.y('out', i)} = ({los[i]} if {x} < {los[i]} else ({his[i]} if "
                       f"{x} > {his[i]} else {x}))" if self.limited else f"{k.y('out', i)} = {x}")
            return True
        if k.what == "derivative":
            for i in range(n):
                u = k.u("in", i)
                k.line(f"{k.dx(i)} = ({u} if {k.mode(i)} == 0 else 0.0)" if moded
                       else f"{k.dx(i)} = {u}")
            return True
        if k.what != "witness":
            return False
        j = 0
        if self.limited:          # as witness(): the limit reached, or the input turning inwards
            los, his = k.param(self.lower), k.param(self.upper)
            for i in range(n):
                x, v, m = k.x(i), k.u("in", i), k.mode(i)
                k.line(f"{k.w(i)} = ({x} - {his[i]}) if {m} == 0 else "
                       f"((-{v}) if {m} > 0 else {v})")
                k.line(f"{k.w(n + i)} = ({los[i]} - {x}) if {m} == 0 else -1.0")
            j = 2 * n
        for i in range(self.n_triggers):
            k.line(f"{k.w(j + i)} = {k.u('reset', i)}")
        return True


class _IntegratorModes:
    """Per-run modes of a limited or resettable Integrator.

    ``m[i]``: 0 free, +1/-1 held at the upper/lower limit; ``trigger``: the
    activity (``> 0``) of the reset trigger at the last accepted point. In a batch
    (shapes ``(M, n)`` and ``(M, n_triggers)``) also the runs' ``limits`` and ``x0``,
    and ``reset_runs``: the runs the last reset acted on.
    """

    __slots__ = ("m", "trigger", "started", "limits", "x0", "reset_runs")

    def __init__(self, n, n_triggers):
        self.m = np.zeros(n, dtype=np.int8)
        self.trigger = np.zeros(n_triggers, dtype=bool)
        self.started = False
        self.limits = self.x0 = None
        self.reset_runs = ()


@register
class Derivative(LinearBlock):
    """Filtered derivative ``s / (tau s + 1)``, elementwise.

    Ports
    -----
    in : any width ``w``.
    out : width ``w``.

    Parameters
    ----------
    tau : float, default 0.01
        Filter time constant in s, > 0. The filter differentiates well below
        ``1/tau`` rad/s and its gain levels off at ``1/tau`` above; 0.01 s
        suits signals up to about 10 rad/s. The paper uses 0.1 s.

    States
    ------
    ``w`` states ``w_i`` with ``w_i' = (u_i - w_i) / tau``, zero initial
    state; the output is ``(u - w) / tau``.

    Feedthrough
    -----------
    ``in -> out`` (a biproper filter).

    Notes
    -----
    Because the initial state is zero, the output at ``t0`` is
    ``u(t0) / tau``: a non-zero initial input gives an initial spike that
    decays with time constant ``tau`` (the response of ``s/(tau s + 1)`` to a
    step of height ``u(t0)``). The block is linear and may be fused.
    """

    parameters = (Param("tau", 0.01, "filter time constant, s (> 0)", "number"),)

    def setup(self):
        self.tau = as_positive("tau", self.params["tau"])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        eye = np.eye(w) / self.tau
        self.set_model(-eye, eye, -eye, eye)


_RESERVED = ("t", "x", "u")


@register
class NonlinearSystem(Block):
    """Nonlinear system ``x' = f(t, x, u)``, ``y = h(t, x, u)``.

    Ports
    -----
    in : width ``inputs`` (absent when ``inputs = 0``), or one port per name
        when ``inputs`` names them.
    out : width ``outputs``, by default the size of ``h`` at ``(0, x0, 0)``.

    Parameters
    ----------
    f : str, list of str, or callable
        Right-hand side. In a diagram file: a safe expression (see
        :mod:`blocksim.expr`) of ``t`` (s), ``x`` and ``u`` (arrays:
        ``x[0]``, ``u[1]``) and the ``constants``, giving ``n`` values, or
        one expression per state. From Python: a callable ``f(t, x, u)``
        returning ``n`` values (it must not modify its arguments).
    h : str, list of str, callable or None, default None
        Output map, same forms as ``f``; ``None`` means ``y = x``.
    x0 : float or array_like
        Initial state; its size is the number of states ``n`` (required).
    inputs : int, list of str or dict, default 1
        Width of ``in`` (0 for an autonomous system); or the names of the
        input ports (each of width 1), or a mapping port name -> width such
        as ``{v: 1, d: 2}``. Named ports are variables of the expressions
        under their own names (``u`` is then not defined).
    outputs : int or None, default None
        Width of ``out``; ``None`` infers it by evaluating ``h`` at
        ``t = 0``, ``x = x0``, ``u = 0``.
    constants : dict, default {}
        Named numbers or arrays visible to the expressions (e.g. ``{k: 2}``).
    let : dict, default {}
        Local definitions, evaluated in order before ``f`` and ``h``: name ->
        expression of ``t``, ``x``, the inputs, the constants and the
        definitions above it (e.g. ``{r: "sqrt(x[0]**2 + x[1]**2)"}``).
    feedthrough : bool or None, default None
        Whether ``h`` depends on ``u`` (direct feedthrough). ``None`` infers
        it from the expressions: none without ``h`` (``y = x``), else
        whether an input appears in ``h`` (directly or through ``let``); a callable ``h`` counts as
        feedthrough. An explicit value overrides: ``False`` when ``h`` only
        seems to use ``u`` (``u`` is then still passed to ``h`` but must
        not matter), ``True`` to keep the block in the evaluation order
        after its input.

    States
    ------
    ``n = size(x0)`` states starting at ``x0``.

    Feedthrough
    -----------
    ``in -> out`` when ``feedthrough`` is true, or when it is ``None`` and
    ``u`` appears in ``h``. A plant ``x' = f(x, u)``, ``y = x`` or
    ``y = h(x)`` therefore closes a feedback loop without an algebraic loop.

    Notes
    -----
    Never fused (nonlinear). An expression that fails at run time stops the
    simulation with an error naming the block.
    """

    parameters = (
        Param("f", REQUIRED, "x' = f(t, x, u): expression(s) or callable", "expr"),
        Param("h", None, "y = h(t, x, u): expression(s) or callable; None: y = x", "expr"),
        Param("x0", REQUIRED, "initial state (n,)", "vector"),
        Param("inputs", 1, "width of the input u, or names (list) or {name: width} of the "
              "input ports", "ports"),
        Param("outputs", None, "width of the output y (None: from h at t=0)", "int"),
        Param("constants", None, "named constants of the expressions", "constants"),
        Param("feedthrough", None, "h depends on u (None: whether u appears in h)", "bool"),
        Param("let", None, "local definitions {name: expression}, evaluated in order",
              "definitions"),
    )

    #: (batched where the expressions are columnwise; the initial state is the batch's)
    batch_varying = ("x0", "constants")

    @classmethod
    def expression_variables(cls, params):
        """Names the expressions bind themselves (``t``, ``x``, the inputs, ``let``)."""
        ports = _system_ports(params.get("inputs", 1), None)
        return {"t", "x", *ports, *(params.get("let") or {})}

    def setup(self):
        x0 = as_vector("x0", self.params["x0"])
        ports = _system_ports(self.params["inputs"], self.param_error)
        variables = ("t", "x", *ports)
        consts = parse_constants("constants", self.params["constants"], variables)
        defs = Definitions("let", self.params["let"], variables, consts)
        self.f = SystemFunction("f", self.params["f"], variables, consts, defs)
        h = self.params["h"]
        self.h = None if h is None else SystemFunction("h", h, variables, consts, defs)
        n = x0.size
        u0 = [np.zeros(w) for w in ports.values()]
        self._u0 = u0
        self._ports = dict(ports)
        if self.f.exprs is not None:
            fx = self.f.probe(0.0, x0.copy(), *u0)
            if fx.size not in (1, n):
                raise self.param_error("f", f"gives {fx.size} values for {n} states")
        if self.params["outputs"] is not None:
            p = as_int("outputs", self.params["outputs"], minimum=1)
        elif self.h is None:
            p = n
        else:
            p = self.h.probe(0.0, x0.copy(), *u0).size
        if p == 0:
            raise self.param_error("h", "gives no values")
        self.n_states = n
        self.x0 = x0
        ft = self.params["feedthrough"]
        if ft is not None and not isinstance(ft, (bool, np.bool_)):
            raise self.param_error("feedthrough", f"expected true, false or null, got {ft!r}")
        port_of = {v: ("in" if v == "u" else v) for v in ports}
        self.declare_ports(inputs={port_of[v]: w for v, w in ports.items() if w},
                           outputs={"out": p})
        if ft is None:
            through = [port_of[v] for v, w in ports.items()
                       if w and self.h is not None and self.h.uses(v)]
        else:
            through = [port_of[v] for v, w in ports.items() if w] if ft else []
        self.set_feedthrough([(q, "out") for q in through])
        # A batch of runs at once (x of shape (M, n)) when f and h are columnwise.
        self.batched = self.f.columnwise and (self.h is None or self.h.columnwise)

    def batch_compatible(self, runs):
        return constants_match([r.f for r in runs])

    def start_batch(self, t0, runs):
        # (the work of a batch: the runs' constants, a column each, or None if equal)
        return batch_constants([r.f for r in runs])

    def output(self, t, x, u, y, work):
        if self.h is None:
            y[0][:] = x
        elif x.ndim == 2:      # (a batch)
            self.h.evaluate_batch(y[0], t, x, *(u or self._u0), constants=work)
        else:
            self.h.evaluate_into(y[0], t, x, *(u or self._u0))

    def derivative(self, t, x, u, dx, work):
        if x.ndim == 2:
            self.f.evaluate_batch(dx, t, x, *(u or self._u0), constants=work)
        else:
            self.f.evaluate_into(dx, t, x, *(u or self._u0))

    def kernel(self, k):
        from .kernel_expr import system_function

        n = self.n_states
        args = {"t": k.t, "x": [k.x(i) for i in range(n)]}
        for v, w in self._ports.items():
            port = "in" if v == "u" else v
            args[v] = [k.u(port, i) for i in range(w)] if port in self.inputs else \
                ["0.0"] * w
        if k.what == "derivative":
            for i, src in enumerate(system_function(k, self.f, n, args)):
                k.line(f"{k.dx(i)} = {src}")
            return True
        if k.what != "output":
            return False
        p = self.outputs["out"]
        if self.h is None:
            for i in range(p):
                k.line(f"{k.y('out', i)} = {k.x(i)}")
        else:
            for i, src in enumerate(system_function(k, self.h, p, args)):
                k.line(f"{k.y('out', i)} = {src}")
        return True


def _system_ports(value, error):
    """Variable name -> width of a NonlinearSystem's ``inputs`` (``{"u": m}`` for a width).

    A width 0 gives no input port (``u`` is then an empty array); ``error`` is ``None`` to only read names (no checks).
    """
    if isinstance(value, dict) or isinstance(value, (list, tuple)):
        items = value.items() if isinstance(value, dict) else [(n, 1) for n in value]
        out = {}
        for name, w in items:
            if error is None:
                out[name] = w
                continue
            if (not isinstance(name, str) or not name.isidentifier() or name.startswith("_")
                    or name in ("t", "x", "out")):
                raise error("inputs", f"input names must be identifiers other than t, x "
                            f"and out, not starting with '_'; got {name!r}")
            if name in out:
                raise error("inputs", f"input name {name!r} given twice")
            out[name] = as_int("inputs", w, minimum=1)
        if error is not None and not out:
            raise error("inputs", "needs at least one input name (or a width)")
        return out
    if error is None:
        return {"u": value}
    return {"u": as_int("inputs", value, minimum=0)}   # u is a variable even of width 0
