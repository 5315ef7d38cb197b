"""Linearization of a diagram around an operating point, and trimming.

:func:`linearize` returns the :class:`~blocksim.linear_system.LinearSystem`
from chosen *input points* to chosen *output ports*; :func:`trim` finds an
equilibrium. Both work on the compiled plan (``blocksim.compile``) of an
*augmented* copy of the diagram and never change what the diagram computes.

Input points
------------
An input is named like a port:

- an **output port** ``block.port`` (e.g. ``r.out``, a source's output, or
  ``controller.u``): the input is added to that signal where it leaves the
  block, so every consumer sees ``signal + u`` (a linearization input point
  of Simulink and python-control). With ``openings`` the signal is cut
  there first: consumers see ``u`` alone;
- an **input port** ``block.port``: ``u`` is added to what that port receives
  (the other consumers of the same signal are not affected); an input port
  that nothing drives (a diagram inport) is driven by ``u`` alone;
- a name of :attr:`Diagram.inports <blocksim.model.Diagram.inports>` (all its
  input ports, one shared input) or of :attr:`Diagram.outports` (that
  output port), or ``sub.name`` for an inport/outport of subsystem ``sub``.

An **output** is an output port (or an outport): its signal as its block
computes it, upstream of any input injected at the same port.

Method
------
Block by block (:mod:`blocksim.interconnect`). Near the operating point every
block is ``dx_b = A_b x_b + B_b u_b``, ``y_b = C_b x_b + D_b u_b`` over its own
states and inputs:

- a block with ``linear_model()`` (Gain, Sum, TransferFunction, StateSpace,
  Integrator, the Padé delays, ...) gives its matrices exactly;
- an injection point gives its own exactly (identity from its input unless
  cut, identity from the linearization input);
- any other block with inputs or states is differenced on its own: central
  differences of its ``output``/``derivative`` over its states and inputs,
  each with its own step ``h_j = eps^(1/3) max(1, |z_j|)``. The truncation
  error of a central difference is ``h^2 |f'''| / 6`` and its rounding error
  ``eps |f| / h``; their sum is smallest for ``h ~ eps^(1/3)`` (about 6e-6),
  giving about ``eps^(2/3) ~ 4e-11`` relative error, in those entries only. A
  piecewise-linear block on one piece (a Saturation between its limits) has
  slope exactly 1 or 0 and its quotient is exact;
- sources without states contribute nothing (their outputs are constants).

The interconnection is then closed algebraically: with ``s`` the plan's
signals, ``s = Cx x + Ms s + Es u`` and ``dx = Ax x + Bs s``, so
``s = (I - Ms)^-1 (Cx x + Es u)``: a forward substitution in the plan's
evaluation order, or a general solve when the diagram solves algebraic loops
(a singular ``I - Ms`` is refused naming the loop). An all-linear diagram is
thus linearized with rounding error only (about 1e-15 relative) and no
difference taken.

The blocks' modes (saturated or not, relay state) are chosen once at the
operating point, from its signals, and held for every perturbation: the model
is the one of the branch the diagram is on. A Delay is replaced by a Padé
approximant of order ``pade_order`` (numerator and denominator of degree
``pade_order``), or rejected; discrete blocks (a sample time and inputs) are
rejected: the model is continuous-time. Sampled sources without inputs
(noise) are held at their first value.
"""

from __future__ import annotations

import math

import numpy as np

from .blocks.base import Block
from .blocks.linear import LinearBlock, tf_to_ss
from .compile import compile_diagram
from .errors import DiagramError, did_you_mean
from .interconnect import Interconnection, difference_jacobian
from .linear_system import LinearSystem
from .model import Diagram, PortRef

__all__ = ["linearize", "trim", "TrimResult", "pade", "step_deviation"]

_EPS = np.finfo(float).eps
STEP = _EPS ** (1.0 / 3.0)
"""Relative finite-difference step ``eps^(1/3)`` (see the module docstring)."""


def linearize(diagram, inputs=None, outputs=None, t=0.0, x=None, u=None, pade_order=None,
              openings=()):
    """The linear model of ``diagram`` from ``inputs`` to ``outputs`` at an operating point.

    Parameters
    ----------
    diagram : Diagram
    inputs : sequence of str, optional
        Input points (see the module docstring): ``"block.port"`` of an
        output or input port, or an inport name. Default: the diagram's
        inports.
    outputs : sequence of str, optional
        Output ports or outport names. Default: the diagram's outports.
    t : float
        Time of the operating point, s (sources are evaluated there).
    x : array_like, dict or TrimResult, optional
        States at the operating point: a vector in the order of
        ``blocksim.compile_diagram(diagram).state_names()``, a dict
        ``block -> values``, or the result of :func:`trim`. Default: the
        blocks' initial states.
    u : array_like, optional
        Values of the inputs at the operating point, stacked (default 0:
        the diagram's own signals).
    pade_order : int, optional
        Replace each Delay by its Padé approximant of this order (1 to 10).
        ``None`` rejects diagrams with delays.
    openings : sequence of str
        Output ports whose signal is cut at the operating point: their
        consumers see only what an input injects there (a loop opening).
        ``linearize(d, ["c.u"], ["c.u"], openings=["c.u"])`` gives ``-L``,
        with ``L`` the loop transfer function broken at ``c.u``.

    Returns
    -------
    LinearSystem
        States named ``block`` or ``block[i]``, inputs and outputs named as
        given (``name[i]`` for wide ports); ``operating_point`` holds ``t``,
        ``x``, ``u`` and ``y`` there.

    Raises
    ------
    DiagramError
        An unknown port, a delay without ``pade_order``, a discrete block,
        an algebraic loop.
    """
    setup = _Setup(diagram, inputs, outputs, openings, pade_order, t)
    x_op = setup.states(x)
    u_op = setup.input_vector(u)
    setup.operating_point(x_op, u_op)
    z0 = np.concatenate([setup.ctx.x.copy(), u_op])
    n = setup.n
    f0, y0 = setup.evaluate(z0)
    A, B, C, D = setup.interconnection().close(setup.out_rows)
    op = {"t": float(t), "x": z0[:n], "u": u_op, "y": y0, "dx": f0}
    return LinearSystem(A, B, C, D, setup.plan.state_names(), setup.input_names,
                        setup.output_names, op)


def step_deviation(diagram, input, output, size=1.0, t_final=10.0, t=0.0, x=None, u=None,
                   openings=(), **options):
    """Nonlinear response to a step at an input point, minus the unperturbed response.

    The diagram runs twice from the operating point ``(t, x, u)`` (delays
    kept as they are): once as it is, once with ``size`` added at ``input``
    from ``t`` on. Their difference at ``output`` is what the linear model's
    step response (times ``size``) approximates.

    Parameters
    ----------
    diagram : Diagram
    input, output : str
        One input point and one output port, as for :func:`linearize`.
    size : float
        Step height, units of the input.
    t_final : float
        End time, s.
    t, x, u : as for :func:`linearize`
    openings : sequence of str
        As for :func:`linearize`.
    **options
        Options of :func:`blocksim.simulate` (``solver``, ``dt``, ``rtol``...);
        adaptive solvers log every ``(t_final - t) / 1000`` s unless
        ``output_interval`` is given.

    Returns
    -------
    t : ndarray, shape (k,)
        Times, s.
    dy : ndarray, shape (k, w)
        Output deviation at those times (``w`` the output's width).
    """
    from .simulate import simulate

    setup = _Setup(diagram, [input], [output], openings, None, t, reject_delays=False,
                   replace_delays=False)
    x_op = setup.states(x)
    u_op = setup.input_vector(u)
    runs = []
    span = float(t_final) - float(t)
    if options.get("solver", "RK45") not in ("euler", "heun", "rk4"):
        # Both runs on one grid (the solvers' dense output): no interpolation error.
        options.setdefault("output_interval", span / 1000.0)
    for extra in (0.0, float(size)):
        setup.plan.x0[:] = x_op
        setup.delta[:] = u_op + extra
        res = simulate(setup.plan, t0=float(t), t_final=float(t_final), **options)
        runs.append(res)
    name = setup.logged_outputs[0]
    t0_, t1_ = np.asarray(runs[0].t), np.asarray(runs[1].t)
    base = np.asarray(runs[0][name], dtype=float).reshape(t0_.size, -1)
    moved = np.asarray(runs[1][name], dtype=float).reshape(t1_.size, -1)
    tt = t1_
    if t0_.shape != t1_.shape or not np.allclose(t0_, t1_):
        base = np.stack([np.interp(tt, t0_, base[:, i]) for i in range(base.shape[1])], axis=1)
    dy = moved - base
    return tt - float(t), dy


class TrimResult:
    """An equilibrium found by :func:`trim`.

    Parameters
    ----------
    x, state_names, residual, success, message, u
        As the attributes below (``max_residual`` is derived).

    Attributes
    ----------
    x : ndarray, shape (n,)
        States, in the order of ``compile_diagram(diagram).state_names()``.
    state_names : list of str
    residual : ndarray, shape (n,)
        ``dx/dt`` at ``x`` (state units per s).
    max_residual : float
        ``max |residual|``.
    success : bool
        Whether the solver converged (``max_residual <= tol``).
    message : str
    u : ndarray
        The inputs it holds for.
    """

    def __init__(self, x, state_names, residual, success, message, u):
        self.x, self.state_names, self.residual = x, state_names, residual
        self.max_residual = float(np.max(np.abs(residual))) if residual.size else 0.0
        self.success, self.message, self.u = success, message, u

    def __repr__(self):
        return (f"<TrimResult {'converged' if self.success else 'FAILED'}: max |dx/dt| = "
                f"{self.max_residual:.3g}>")


def trim(diagram, inputs=(), u=None, x0=None, t=0.0, tol=1e-10, max_evaluations=2000):
    """Find states where every derivative vanishes, for given inputs.

    Parameters
    ----------
    diagram : Diagram
    inputs : sequence of str
        Input points (as for :func:`linearize`) whose values ``u`` are held.
    u : array_like, optional
        Their stacked values (default 0).
    x0 : array_like or dict, optional
        Initial guess (default: the blocks' initial states), same forms as
        ``x`` of :func:`linearize`.
    t : float
        Time, s (sources are evaluated there).
    tol : float
        Largest accepted ``|dx/dt|``.
    max_evaluations : int
        Limit of the solver's function evaluations.

    Returns
    -------
    TrimResult

    Notes
    -----
    :func:`scipy.optimize.least_squares` (trust region) on ``dx/dt(x) = 0``.
    Delays are identities at an equilibrium: they are replaced by a first
    order Padé approximant (gain 1 at s = 0), whose states are not returned.
    Modes (saturations) are chosen afresh at every evaluation.
    """
    from scipy.optimize import least_squares

    setup = _Setup(diagram, inputs, (), (), 1, t, reject_delays=False)
    x_start = setup.states(x0)
    u_op = setup.input_vector(u)
    setup.operating_point(x_start, u_op)
    n = setup.n
    if n == 0:
        return TrimResult(np.zeros(0), [], np.zeros(0), True, "no states", u_op)

    def fun(xv):
        f, _ = setup.evaluate(np.concatenate([xv, u_op]), modes=True)
        return f

    sol = least_squares(fun, setup.ctx.x.copy(), xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=max_evaluations)
    res = fun(sol.x)
    ok = bool(np.max(np.abs(res)) <= tol)
    x_orig = setup.to_original(sol.x)
    return TrimResult(x_orig, list(setup.orig_names), res[setup.orig_index], ok,
                      sol.message if ok else f"max |dx/dt| = {np.max(np.abs(res)):.3g} > "
                                                 f"tol = {tol:g}: {sol.message}", u_op)


def pade(tau, order):
    """Padé approximant of ``exp(-tau s)`` with numerator and denominator of degree ``order``.

    Parameters
    ----------
    tau : float
        Delay, s (>= 0).
    order : int
        1 to 10.

    Returns
    -------
    num, den : ndarray
        Coefficients in descending powers of ``s``; ``den[0] = 1``. The
        same as ``control.pade(tau, order)``.
    """
    N = int(order)
    c = [math.factorial(2 * N - k) * math.factorial(N)
         / (math.factorial(2 * N) * math.factorial(k) * math.factorial(N - k)) for k in range(N + 1)]
    num = np.array([c[k] * (-tau) ** k for k in range(N + 1)])[::-1]
    den = np.array([c[k] * tau ** k for k in range(N + 1)])[::-1]
    return num / den[0], den / den[0]


# -- the augmented diagram -------------------------------------------------------------
class _Point(Block):
    """Injection point: ``out = in + delta`` (``delta`` alone when ``cut`` or undriven).

    ``injects``: whether ``delta`` is the linearization's input vector (a
    point made only to cut a signal holds zeros of its own).
    """

    type_name = "LinearizationPoint"

    def __init__(self, delta, offset, width, driven, cut, injects=True):
        self._delta, self._offset, self._width = delta, offset, width
        self.driven, self.cut, self.injects = driven, cut, injects
        super().__init__()

    def jacobian(self):
        """``(D, E, offset)``: ``d out = D d in + E d delta[offset:offset + w]``, exactly."""
        w = self.outputs["out"]
        D = np.eye(w) if (self.driven and not self.cut) else np.zeros((w, self.inputs.get("in", 0)))
        E = np.eye(w) if self.injects else np.zeros((w, 0))
        return D, E, self._offset

    def setup(self):
        ins = {"in": self._width} if self.driven else {}
        self.declare_ports(inputs=ins, outputs={"out": self._width})
        self.set_feedthrough([("in", "out")] if self.driven else [])

    def output_widths(self, in_widths):
        return {"out": self._width or in_widths.get("in")}

    def output(self, t, x, u, y, work):
        w = y[0].size
        d = self._delta[self._offset:self._offset + w]
        if self.driven and not self.cut:
            np.add(u[0], d, out=y[0])
        else:
            y[0][:] = d


class _Spec:
    """A resolved input or output: kind ``"out"`` (one output port) or ``"in"`` (input ports)."""

    def __init__(self, text, kind, refs):
        self.text, self.kind, self.refs = text, kind, refs


def _resolve(diagram, text, want):
    """The ports ``text`` names; ``want`` is ``"input"`` (any port) or ``"output"``."""
    if isinstance(text, PortRef):
        text = str(text)
    if not isinstance(text, str) or not text.strip():
        raise DiagramError(f"expected a port 'block.port', got {text!r}")
    text = text.strip()
    if text in diagram.inports and want == "input":
        return _Spec(text, "in", list(diagram.inports[text]))
    if text in diagram.outports:
        return _Spec(text, "out", [diagram.outports[text]])
    path, dot, port = text.rpartition(".")
    group = diagram.groups.get(path) if dot else None
    if group is not None and port in group.get("outports", {}):
        return _Spec(text, "out", [_ref(group["outports"][port])])
    if group is not None and port in group.get("inports", {}) and want == "input":
        return _Spec(text, "in", [_ref(r) for r in group["inports"][port]])
    block = path if dot else text
    if block in diagram.blocks:
        b = diagram.blocks[block]
        if not dot:
            if len(b.outputs) == 1:
                return _Spec(text, "out", [PortRef(block, next(iter(b.outputs)))])
        elif port in b.outputs:
            return _Spec(text, "out", [PortRef(block, port)])
        elif port in b.inputs and want == "input":
            return _Spec(text, "in", [PortRef(block, port)])
    known = [str(PortRef(n, p)) for n, b in diagram.blocks.items()
             for p in (list(b.outputs) + (list(b.inputs) if want == "input" else []))]
    known += list(diagram.outports) + (list(diagram.inports) if want == "input" else [])
    what = "an input point (any port or inport)" if want == "input" else "an output port"
    raise DiagramError(f"{text!r} is not {what} of the diagram" + did_you_mean(text, known))


def _ref(value):
    if isinstance(value, PortRef):
        return value
    block, _, port = str(value).rpartition(".")
    return PortRef(block, port)


class _Setup:
    """The augmented plan, the operating point and the function ``z -> (dx, y)``."""

    def __init__(self, diagram, inputs, outputs, openings, pade_order, t, reject_delays=True,
                 replace_delays=True):
        if not isinstance(diagram, Diagram):
            raise TypeError(f"expected a Diagram, got {type(diagram).__name__}")
        self.diagram, self.t = diagram, float(t)
        if not math.isfinite(self.t):
            raise DiagramError(f"the operating time t must be finite, got {t!r}")
        if pade_order is not None:
            if (isinstance(pade_order, bool) or not isinstance(pade_order, (int, np.integer))
                    or not 1 <= pade_order <= 10):
                raise DiagramError(f"pade_order must be an integer from 1 to 10, got "
                                   f"{pade_order!r}")
        if inputs is None:
            inputs = list(diagram.inports)
        if outputs is None:
            outputs = list(diagram.outports)
        if isinstance(inputs, (str, PortRef)):
            inputs = [inputs]
        if isinstance(outputs, (str, PortRef)):
            outputs = [outputs]
        if isinstance(openings, (str, PortRef)):
            openings = [openings]
        self.in_specs = [_resolve(diagram, s, "input") for s in inputs]
        self.out_specs = [_resolve(diagram, s, "output") for s in outputs]
        cuts = set()
        for s in openings:
            spec = _resolve(diagram, s, "output")
            if spec.kind != "out":
                raise DiagramError(f"opening {s!r} must be an output port")
            cuts.add(spec.refs[0])
        seen = set()
        for spec in self.in_specs:
            for r in spec.refs:
                if (spec.kind, r) in seen:
                    raise DiagramError(f"input point {spec.text!r} is given twice")
                seen.add((spec.kind, r))
        self._check_blocks(diagram, pade_order, reject_delays)

        # First pass: widths of every port (delays still in place).
        self.delta = np.zeros(0)
        aug, points = self._augment(diagram, cuts, {}, widths=None)
        plan0 = compile_diagram(aug, fuse=False)
        self.orig_names = plan0.state_names()
        self.orig_slices = {b: sl for b, sl in plan0.state_slices.items()
                            if b in diagram.blocks and sl.stop > sl.start}
        self.orig_x0 = plan0.x0.copy()
        widths = plan0.widths
        # Widths of the inputs, then the shared injection vector.
        self.input_names, offsets, k = [], [], 0
        for spec in self.in_specs:
            w = widths[PortRef(points[(spec.text, 0)], "out")]
            offsets.append(k)
            self.input_names += _wide(spec.text, w)
            k += w
        self.m = k
        self.delta = np.zeros(k)
        self.offsets = offsets
        replace = {}
        for name, b in diagram.blocks.items():
            if b.transport_delay and replace_delays:
                w = widths[PortRef(name, "out")]
                replace[name] = _PadeDelay(b.transport_delay, pade_order, w)
        aug, points = self._augment(diagram, cuts, replace, widths)
        self.logged_outputs = []
        for k, spec in enumerate(self.out_specs):
            name = f"__lin_y{k}"
            aug.name_signal(name, spec.refs[0])
            self.logged_outputs.append(name)
        self.plan = compile_diagram(aug)
        self.pade_blocks = sorted(replace)
        self.n = self.plan.n_states
        self.out_slices, self.output_names = [], []
        for spec in self.out_specs:
            ref = spec.refs[0]
            sl = self.plan.signal_slices[ref]
            self.out_slices.append(sl)
            self.output_names += _wide(spec.text, sl.stop - sl.start)
        self.p = len(self.output_names)
        self.out_rows = (np.concatenate([np.arange(sl.start, sl.stop) for sl in self.out_slices])
                         if self.out_slices else np.zeros(0, dtype=int))
        self.ctx = self.plan.new_context(self.t)
        # Where each original state sits in the augmented state vector.
        idx = np.zeros(len(self.orig_names), dtype=int)
        for b, sl in self.orig_slices.items():
            sl2 = self.plan.state_slices[b]
            idx[sl] = np.arange(sl2.start, sl2.stop)
        self.orig_index = idx

    # -- checks --------------------------------------------------------------
    @staticmethod
    def _check_blocks(diagram, pade_order, reject_delays):
        for name in sorted(diagram.blocks):
            b = diagram.blocks[name]
            if b.sample_time is not None and b.inputs:
                raise DiagramError(
                    f"discrete block ({b.type_name}, sample time {b.sample_time[0]:g} s): "
                    f"linearize gives continuous-time models; replace it by its "
                    f"continuous counterpart to linearize", block=name)
            if b.transport_delay and pade_order is None and reject_delays:
                raise DiagramError(
                    f"transport delay of {b.transport_delay:g} s has no finite-dimensional "
                    f"linear model: give pade_order (e.g. pade_order=3, --pade 3) to replace "
                    f"it by a Padé approximant", block=name)

    # -- building --------------------------------------------------------------
    def _augment(self, diagram, cuts, replace, widths):
        """A copy of ``diagram`` with injection points and replaced delays.

        Returns the diagram and ``(spec text, k) -> point block name``.
        """
        aug = Diagram(diagram.name, diagram.description, diagram.simulation, diagram.source)
        for name, b in diagram.blocks.items():
            # fresh instances: compiling the copy must not configure the diagram's own
            aug.add(name, replace.get(name) or b.copy(), where=diagram.where.get(("block", name)))
        drivers = diagram.driver_of()
        points, taken = {}, set(diagram.blocks)

        def fresh(stem):
            k = 0
            while f"{stem}{k}" in taken:
                k += 1
            taken.add(f"{stem}{k}")
            return f"{stem}{k}"

        out_point = {}   # output port -> point block
        in_point = {}    # input port -> point block
        for i, spec in enumerate(self.in_specs):
            off = self.offsets[i] if widths is not None else 0
            for k, ref in enumerate(spec.refs):
                if spec.kind == "out":
                    w = widths[ref] if widths is not None else None
                    pname = fresh("__lin_u")
                    aug.add(pname, _Point(self.delta, off, w, True, ref in cuts))
                    aug.connect(ref, f"{pname}.in")
                    out_point[ref] = pname
                else:
                    src = drivers.get(ref)
                    w = widths[src] if (widths is not None and src is not None) else None
                    if src is None:
                        # An undriven input port (a diagram inport): the width it declares.
                        w = diagram.blocks[ref.block].expected_input_widths().get(ref.port) or 1
                    pname = fresh("__lin_u")
                    aug.add(pname, _Point(self.delta, off, w, src is not None, False))
                    if src is not None:
                        aug.connect(src, f"{pname}.in")
                    in_point[ref] = pname
                points[(spec.text, k)] = pname
        for ref in cuts - set(out_point):
            pname = fresh("__lin_cut")
            aug.add(pname, _Point(np.zeros(1), 0, widths[ref] if widths else None, True, True,
                                  injects=False))
            aug.connect(ref, f"{pname}.in")
            out_point[ref] = pname
        for c in diagram.connections:
            if c.dst in in_point:
                aug.connect(f"{in_point[c.dst]}.out", c.dst)
            elif c.src in out_point:
                aug.connect(f"{out_point[c.src]}.out", c.dst)
            else:
                aug.connect(c.src, c.dst)
        for ref, pname in in_point.items():
            if ref not in drivers:
                aug.connect(f"{pname}.out", ref)
        for name, ref in diagram.signals.items():
            aug.name_signal(name, ref)
        return aug, points

    # -- evaluation --------------------------------------------------------------
    def states(self, x):
        """The augmented state vector for ``x`` given by the user (original order)."""
        orig = self.orig_x0.copy()
        if x is not None and hasattr(x, "x") and hasattr(x, "residual"):
            x = x.x
        if isinstance(x, dict):
            for b, v in x.items():
                if b not in self.orig_slices:
                    raise DiagramError(f"x: unknown block {b!r} or a block without states"
                                       + did_you_mean(b, self.orig_slices))
                sl = self.orig_slices[b]
                v = np.asarray(v, dtype=float).reshape(-1)
                if v.size != sl.stop - sl.start:
                    raise DiagramError(f"x: {v.size} values for the {sl.stop - sl.start} "
                                       f"states of block {b!r}")
                orig[sl] = v
        elif x is not None:
            v = np.asarray(x, dtype=float).reshape(-1)
            if v.size != orig.size:
                raise DiagramError(f"x has {v.size} elements; the diagram has {orig.size} "
                                   f"states ({', '.join(self.orig_names[:8])}"
                                   f"{', ...' if orig.size > 8 else ''})")
            orig = v
        if not np.all(np.isfinite(orig)):
            raise DiagramError("x must be finite")
        full = np.zeros(self.plan.n_states)
        full[self.orig_index] = orig
        return full

    def to_original(self, xv):
        return np.asarray(xv)[self.orig_index].copy()

    def input_vector(self, u):
        if u is None:
            return np.zeros(self.m)
        v = np.atleast_1d(np.asarray(u, dtype=float)).reshape(-1)
        if v.size == 1 and self.m > 1:
            v = np.full(self.m, v[0])
        if v.size != self.m:
            raise DiagramError(f"u has {v.size} elements for {self.m} inputs "
                               f"({', '.join(self.input_names)})")
        return v

    def operating_point(self, x, u):
        """Fix the modes at ``(t, x, u)``; set Padé states to their equilibrium."""
        ctx, t = self.ctx, self.t
        self.delta[:] = u
        ctx.x[:] = x
        blocks = self.plan.diagram.blocks
        for _ in range(2 * len(self.pade_blocks) + 2):
            ctx.major(t, ctx.x.copy(), modes=True)
            moved = False
            for name in self.pade_blocks:
                b = blocks[name]
                src = self.plan.drivers[PortRef(name, "in")]
                v = ctx.s[self.plan.signal_slices[src]]
                sl = self.plan.state_slices[name]
                new = b.equilibrium(v)
                if not np.allclose(ctx.x[sl], new, rtol=1e-13, atol=1e-300):
                    ctx.x[sl] = new
                    moved = True
            if not moved:
                break
        ctx.check_finite(t)

    def interconnection(self):
        """Every block's linear model at the current operating point, placed in the plan.

        Linear blocks give their ``linear_model()``; injection points their
        exact ``jacobian()``; any other block with inputs or states its
        central-difference Jacobian (:func:`~blocksim.interconnect.difference_jacobian`,
        step :data:`STEP`) at the signals the context holds, its modes held.
        Sources without states contribute nothing (their outputs are constant).

        Returns
        -------
        Interconnection
        """
        plan, ctx = self.plan, self.ctx
        net = Interconnection(plan, self.m)
        for name, block in plan.diagram.blocks.items():
            if isinstance(block, _Point):
                D, E, offset = block.jacobian()
                net.add_block(name, np.zeros((0, 0)), np.zeros((0, D.shape[1])),
                              np.zeros((D.shape[0], 0)), D)
                net.add_external(name, E, offset)
                continue
            model = block.linear_model()
            if model is not None:
                net.add_block(name, model.A, model.B, model.C, model.D)
            elif block.n_states or (block.inputs and block.outputs):
                x, u, _, _, work = ctx.block_arguments(name)
                net.add_block(name, *difference_jacobian(block, self.t, x, u, work, STEP))
        return net

    def evaluate(self, z, modes=False):
        """``(dx/dt, y)`` at ``z = [x, u]`` (copies)."""
        n = self.n
        self.delta[:] = z[n:]
        if modes:
            self.ctx.major(self.t, z[:n], modes=True)
        dx = self.ctx.rhs(self.t, z[:n]).copy()
        s = self.ctx.s
        y = (np.concatenate([s[sl] for sl in self.out_slices]) if self.out_slices
             else np.zeros(0))
        return dx, y


def _wide(text, w):
    return [text] if w == 1 else [f"{text}[{i}]" for i in range(w)]


class _PadeDelay(LinearBlock):
    """A Delay replaced by its Padé approximant, elementwise over the width."""

    type_name = "PadeDelay"

    def __init__(self, tau, order, width):
        self.tau, self.order, self.width = float(tau), int(order), int(width)
        super().__init__()

    def setup(self):
        num, den = pade(self.tau, self.order)
        A, B, C, D = tf_to_ss(num, den)
        eye = np.eye(self.width)
        self.declare_ports(inputs={"in": self.width}, outputs={"out": self.width})
        self.set_model(np.kron(eye, A), np.kron(eye, B), np.kron(eye, C), np.kron(eye, D))
        m = self._model
        self._eq = -np.linalg.solve(m.A, m.B)

    def equilibrium(self, u):
        """States with ``x' = 0`` for the constant input ``u``."""
        return self._eq @ np.asarray(u, dtype=float)
