"""Math blocks: gains, sums, products, functions and signal routing.

The routing blocks (Mux, Demux, Selector) are linear with a constant ``D``
matrix, so the compiler fuses them with their linear neighbours.
"""

from __future__ import annotations

import math

import numpy as np

from .. import limits as _limits
from ..errors import DiagramError, excerpt
from ..values import describe
from .base import REQUIRED, Block, Param, register
from .checks import MAX_PORTS, as_int, as_matrix, as_port_count
from .expressions import (Definitions, as_output, batch_constants, columnwise, compile_param,
                          constants_match, parse_constants, run_expr)
from .linear import LinearBlock

__all__ = ["Gain", "Sum", "Product", "Function", "Mux", "Demux", "Selector"]


@register
class Gain(LinearBlock):
    """Gain ``y = K u``: elementwise for a scalar ``K``, matrix product else.

    Ports
    -----
    in : any width (scalar ``K``) or ``K.shape[1]``.
    out : the input width (scalar ``K``) or ``K.shape[0]``.

    Parameters
    ----------
    K : float or array_like, shape (p, m)
        Gain; a vector is a row ``(1, m)``.

    Feedthrough
    -----------
    ``in -> out`` unless ``K`` is all zeros.
    """

    parameters = (Param("K", 1.0, "scalar or (p, m) matrix gain", "matrix"),)

    def setup(self):
        K = np.asarray(self.params["K"], dtype=float)
        if K.ndim == 0:
            self.K = None
            self.k = float(K)
            self.declare_ports(inputs={"in": None}, outputs={"out": None})
        else:
            self.K = as_matrix("K", K)
            self.declare_ports(inputs={"in": self.K.shape[1]}, outputs={"out": self.K.shape[0]})

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        K = self.k * np.eye(w) if self.K is None else self.K
        self.set_model(np.zeros((0, 0)), np.zeros((0, w)), np.zeros((K.shape[0], 0)), K)


def _parse_signs(name, value, error):
    limit = _limits.current().max_ports
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return [1.0] * as_port_count(name, value)
    if isinstance(value, str):
        text = value.replace("|", "")
        if not text or any(c not in "+-" for c in text):
            raise error(name, f"expected a string of '+' and '-' such as '+-', got "
                              f"{excerpt(value)}")
        if len(text) > limit:
            raise error(name, f"{len(text)} inputs, more than the limit max_ports = {limit}")
        return [1.0 if c == "+" else -1.0 for c in text]
    if not isinstance(value, (list, tuple, np.ndarray)) or any(
            isinstance(v, (str, bool, dict, list, tuple)) or v is None for v in value):
        raise error(name, f"expected '+-' signs, a count or a list of numbers (weights), "
                          f"got {describe(value)}")
    try:
        signs = [float(v) for v in value]
    except (TypeError, ValueError, OverflowError):
        raise error(name, f"expected '+-' signs, a count or a list of numbers (weights), "
                          f"got {describe(value)}") from None
    if not signs:
        raise error(name, "needs at least one input")
    if len(signs) > limit:
        raise error(name, f"{len(signs)} inputs, more than the limit max_ports = {limit}")
    if not all(math.isfinite(v) for v in signs):
        raise error(name, "weights must be finite")
    return signs


@register
class Sum(LinearBlock):
    """Weighted sum ``y = sum_i s_i u_i`` of the inputs ``in1 ... inN``.

    Ports
    -----
    in1 ... inN : equal widths ``w``; a width-1 input is broadcast.
    out : width ``w``.

    Parameters
    ----------
    signs : str, int or list of float
        ``"+-+"`` (one character per input, ``|`` ignored), a number of
        inputs all added, or explicit weights.

    Feedthrough
    -----------
    Every input to ``out``.
    """

    parameters = (Param("signs", "++", "signs such as '+-', or weights", "any"),)

    def setup(self):
        self.signs = _parse_signs("signs", self.params["signs"], self.param_error)
        self.declare_ports(inputs=[f"in{k + 1}" for k in range(len(self.signs))],
                           outputs={"out": None})

    def output_widths(self, in_widths):
        # Widest known input; in a loop the other inputs follow the output.
        known = [w for w in in_widths.values() if w is not None]
        return {"out": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        blocks = []
        for (port, width), sign in zip(in_widths.items(), self.signs):
            if width == w:
                blocks.append(sign * np.eye(w))
            elif width == 1:
                blocks.append(sign * np.ones((w, 1)))
            else:
                raise DiagramError(f"width {width} does not match the sum's width {w}", port=port)
        D = np.hstack(blocks)
        self.set_model(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((w, 0)), D)


@register
class Product(Block):
    """Elementwise product and quotient of the inputs ``in1 ... inN``.

    Ports
    -----
    in1 ... inN : equal widths ``w``; a width-1 input is broadcast.
    out : width ``w``; width 1 for a single input.

    Parameters
    ----------
    inputs : str or int
        One character per input, ``*`` to multiply and ``/`` to divide, e.g.
        ``"**/"`` for ``u1 * u2 / u3``; or a number of inputs, all
        multiplied. Default 2.

    Feedthrough
    -----------
    Every input to ``out``.

    Notes
    -----
    Computed left to right from 1: ``y = 1 op1 u1 op2 u2 ...``, so ``"/*"``
    is ``u2 / u1``. With a single input the block works across its elements
    (Simulink's collapse mode): ``"*"`` gives the product of the elements,
    ``"/"`` its reciprocal. Division by zero gives ``inf``/``nan``, which the
    simulator reports as a non-finite signal.
    """

    #: (elementwise over a batch's rows; one input: each row's elements)
    batched = True

    parameters = (Param("inputs", 2, "'*'/'/' per input such as '**/', or a count", "any"),)

    def setup(self):
        ops = self.params["inputs"]
        if isinstance(ops, str):
            if not ops or any(c not in "*/" for c in ops):
                raise self.param_error("inputs", f"expected a string of '*' and '/' such as "
                                       f"'**/', got {ops!r}")
            self.ops = ops
        else:
            if isinstance(ops, bool):
                raise self.param_error("inputs", f"expected a count or a pattern, got {ops!r}")
            self.ops = "*" * as_port_count("inputs", ops)
        names = [f"in{k + 1}" for k in range(len(self.ops))]
        self.declare_ports(inputs=names, outputs={"out": 1 if len(names) == 1 else None})

    def output_widths(self, in_widths):
        if len(self.ops) == 1:
            return {"out": 1}
        known = [w for w in in_widths.values() if w is not None]
        return {"out": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        if len(self.ops) > 1:
            for port, width in in_widths.items():
                if width not in (1, w):
                    raise DiagramError(f"width {width} does not match the product's width {w}",
                                       port=port)

    def output(self, t, x, u, y, work):
        # Division by zero: the run's errstate silences numpy, check_finite reports.
        if len(self.ops) == 1:
            if u[0].ndim == 2:      # (a batch: each run's elements)
                p = np.prod(u[0], axis=1)
                y[0][:, 0] = p if self.ops == "*" else 1.0 / p
                return
            p = np.prod(u[0])
            y[0][0] = p if self.ops == "*" else 1.0 / p
            return
        acc = np.ones(y[0].shape)
        for op, v in zip(self.ops, u):
            if op == "*":
                acc *= v
            else:
                acc /= v
        y[0][:] = acc

    def kernel(self, k):
        """Products and quotients, both dialects: the method's operations in its order
        (``1 op1 u1 op2 u2 ...``, a leading ``1 *`` left out: it is exact; one input:
        ``u[0]``'s elements multiplied in order, as ``numpy.prod``), numpy's values for
        a zero divisor (inf, -inf or nan: numba's float division under numpy's error
        model, in Python ``a / b if b else _rt_div0(a, b)``)."""
        if k.what != "output":
            return False

        def quotient(a, b):
            if k.dialect == "numba":
                return f"{a} / {b}"
            return f"({a} / {b} if {b} else _rt_div0({a}, {b}))"

        if len(self.ops) == 1:
            w = self.inputs["in1"]
            acc = k.local("p")
            k.line(f"{acc} = {k.u('in1', 0)}")
            for i in range(1, w):
                k.line(f"{acc} = {acc} * {k.u('in1', i)}")
            k.line(f"{k.y('out')} = {acc if self.ops == '*' else quotient('1.0', acc)}")
            return True
        ports = [f"in{j + 1}" for j in range(len(self.ops))]
        for i in range(self.outputs["out"]):
            factors = [k.u(p, 0 if self.inputs[p] == 1 else i) for p in ports]
            if "/" not in self.ops:
                k.line(f"{k.y('out', i)} = {' * '.join(factors)}")
                continue
            acc = k.local("q")
            for j, (op, v) in enumerate(zip(self.ops, factors)):
                if op == "*":
                    k.line(f"{acc} = {v}" if j == 0 else f"{acc} = {acc} * {v}")
                else:
                    k.line(f"{acc} = {quotient('1.0' if j == 0 else acc, v)}")
            k.line(f"{k.y('out', i)} = {acc}")
        return True


def _input_names(value, error):
    """Port names and variable names of a Function's ``inputs`` parameter."""
    if isinstance(value, (list, tuple)):
        names = list(value)
        if not names:
            raise error("inputs", "needs at least one input name")
        for n in names:
            if not isinstance(n, str) or not n.isidentifier() or n.startswith("_"):
                raise error("inputs", f"input names must be identifiers not starting with "
                            f"'_', got {n!r}")
            if n == "t":
                raise error("inputs", "'t' is the time; choose another input name")
        if len(set(names)) != len(names):
            raise error("inputs", f"input names must be unique, got {names}")
        return names, [[n] for n in names]
    if isinstance(value, bool):
        raise error("inputs", f"expected a count or a list of names, got {value!r}")
    n = as_port_count("inputs", value)
    if n == 1:
        return ["in"], [["u", "u1"]]
    return [f"in{k + 1}" for k in range(n)], [[f"u{k + 1}"] for k in range(n)]


@register
class Function(Block):
    """Output given by a safe expression of the inputs and the time.

    Ports
    -----
    in, or in1 ... inN, or one port per name in ``inputs`` : any widths (or
        the widths given in ``inputs``).
    out : width of the expression's value (or ``width``).

    Parameters
    ----------
    expression : str
        Expression in the safe syntax of :mod:`blocksim.expr`, e.g.
        ``"0.5*((2 + th)*x + r)"``. Required.
    inputs : int, list of str or dict
        Number of inputs ``N`` (default 1), or the names of the inputs, or a
        mapping input name -> width (``{x: 1, v: 3}``; the widths are then
        fixed, not inferred). With a count the variables are ``u1 ... uN``
        on ports ``in1 ... inN``; a single input is port ``in`` and variable
        ``u`` (also ``u1``). With names, each name is both the port and the
        variable.
    width : int or None
        Output width. Default ``None``: the width of the value when every
        input is ones of its width (give it to break a width loop).
    constants : dict
        Named numbers or arrays visible to the expression, e.g.
        ``{"th": 0.0}``. Default none.
    let : dict
        Local definitions, evaluated in order before ``expression``: name ->
        expression of the inputs, ``t``, the constants and the definitions
        above it, e.g. ``{d: "x - y", d2: "d*d"}``. Default none.

    Feedthrough
    -----------
    Every input to ``out``.

    Notes
    -----
    Each input is a 1-D array, width 1 included (``u[0]`` is its scalar;
    build vectors with ``hstack``/``concatenate``, or ``array`` of
    scalars); the time ``t`` (s) is a variable too. A scalar value is
    broadcast to the output width. The expression is compiled once, when the
    block is made; an unknown name is an error then.
    """

    #: (batched where elementwise; constants that differ are bound per run)
    batch_varying = ("constants",)

    parameters = (
        Param("expression", REQUIRED, "expression of the inputs and t", "expr"),
        Param("inputs", 1, "number of inputs, list of input names, or {name: width}",
              "ports"),
        Param("width", None, "output width (default: from evaluation)", "int"),
        Param("constants", None, "named constants of the expression", "constants"),
        Param("let", None, "local definitions {name: expression}, evaluated in order",
              "definitions"),
    )

    @classmethod
    def expression_variables(cls, params):
        """Names the expression binds itself (the inputs, ``t``, ``let``)."""
        value = params.get("inputs", 1)
        try:
            _, variables = _input_names(list(value) if isinstance(value, dict) else value,
                                        lambda p, m: ValueError(m))
        except (ValueError, TypeError, DiagramError):
            variables = []
        return {"t", *(v for vs in variables for v in vs), *(params.get("let") or {})}

    def setup(self):
        value = self.params["inputs"]
        widths = None
        if isinstance(value, dict):
            widths = {k: as_int("inputs", w, minimum=1) for k, w in value.items()}
            value = list(value)
        ports, variables = _input_names(value, self.param_error)
        self.variables = dict(zip(ports, variables))
        names = [v for vs in variables for v in vs] + ["t"]
        self.constants = parse_constants("constants", self.params["constants"], names)
        self.defs = Definitions("let", self.params["let"], names, self.constants)
        self.expr = compile_param("expression", self.params["expression"],
                                  names + list(self.defs.names), self.constants)
        self._free = None       # (start_batch's expression with free constants)
        w = self.params["width"]
        self.width = None if w is None else as_int("width", w, minimum=1)
        self.declare_ports(inputs=widths or ports, outputs={"out": self.width})

    def _env(self, t, u):
        env = dict(self.constants)
        env["t"] = t
        for value, names in zip(u, self.variables.values()):
            for n in names:
                env[n] = value
        self.defs.apply(env)
        return env

    def output_widths(self, in_widths):
        if self.width is not None:
            return {"out": self.width}
        if any(w is None for w in in_widths.values()):
            return {"out": None}
        trial = [np.ones(in_widths[p]) for p in self.variables]
        with np.errstate(all="ignore"):
            try:
                value = self.expr.evaluate(self._env(0.0, trial))
            except DiagramError as err:
                raise err.located(param="expression")
        return {"out": as_output(value, error=lambda m: self.param_error("expression", m)).size}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        # How each input is handed to the expression: a width-1 input used only
        # elementwise as a Python float, an index-only input as a list of
        # floats, else the array itself (same values, a fraction of the cost).
        self._bind = []
        for port, names in self.variables.items():
            used = [n for n in names if n in self.expr.names]
            if self.defs:   # the definitions see the inputs as arrays
                mode = "array"
            elif in_widths[port] == 1 and used and all(self.expr.scalar_safe(n) for n in used):
                mode = "float"
            elif used and all(self.expr.indexed_only(n) for n in used):
                mode = "list"
            else:
                mode = "array"
            self._bind.append((tuple(names), mode))
        self._fast_env = dict(self.constants)
        # A batch of runs at once when every input goes in as a float and the
        # expression is elementwise without branches: columns instead of floats.
        self.batched = (out_widths["out"] == 1 and bool(self._bind)
                        and all(mode == "float" for _, mode in self._bind)
                        and _branch_free(self.expr.source))

    def batch_compatible(self, runs):
        # constants that differ are bound per run: the expression must then keep the
        # runs apart (each input and constant one value per run)
        if not constants_match(runs):
            return False
        return batch_constants(runs) is None or columnwise(
            self.expr.source, (), self.constants, scalars=("t", *self.expr.names))

    def start_batch(self, t0, runs):
        # The runs share the expression; their constants are compiled in where equal,
        # else bound per run (a column each) in the expression compiled without them.
        per_run = batch_constants(runs)
        if per_run is None:
            return _BatchEnv(dict(self._fast_env), self.expr)
        if self._free is None:
            names = [n for ns in self.variables.values() for n in ns] + ["t"]
            self._free = compile_param("expression", self.params["expression"],
                                       names + list(self.constants))
        return _BatchEnv(per_run, self._free)

    def output(self, t, x, u, y, work):
        if isinstance(work, _BatchEnv):
            self._output_batch(t, u, y, work)
            return
        env = self._fast_env
        env["t"] = t
        for value, (names, mode) in zip(u, self._bind):
            v = value.item() if mode == "float" else value.tolist() if mode == "list" else value
            for n in names:
                env[n] = v
        if self.defs.items:
            self.defs.apply(env)
        value = run_expr(self.expr, env)
        if type(value) is float:
            y[0].fill(value)
            return
        if type(value) is not np.ndarray or value.size != y[0].size:
            value = as_output(value, y[0].size)
        y[0][:] = value

    def kernel(self, k):
        from .kernel_expr import scalar

        if k.what != "output":
            return False
        if self.defs.items:
            k.fail("local definitions (let)")
        args, numpy_names = {"t": k.t}, []
        for (port, names), (_, mode) in zip(self.variables.items(), self._bind):
            srcs = [k.u(port, i) for i in range(self.inputs[port])]
            for n in names:
                args[n] = srcs[0] if mode == "float" else srcs
                if mode == "array":
                    numpy_names.append(n)
        value = k.local("f")
        k.line(f"{value} = {scalar(k, self.expr, args, self.constants, numpy_names)}")
        for i in range(self.outputs["out"]):     # a scalar fills the output
            k.line(f"{k.y('out', i)} = {value}")
        return True

    def _output_batch(self, t, u, y, work):
        """:meth:`output` for M runs: each float input as its column, shape (M,)."""
        env = work.env
        env["t"] = t
        for value, (names, _) in zip(u, self._bind):
            col = value[:, 0]
            for n in names:
                env[n] = col
        y[0][:, 0] = run_expr(work.expr, env)


class _BatchEnv:
    """A batch of Function runs: the expression's environment (the runs' constants, a
    column each, where they differ) and the compiled expression it goes with."""

    __slots__ = ("env", "expr")

    def __init__(self, env, expr):
        self.env, self.expr = env, expr


def _branch_free(source):
    """No conditional expression and no ``and``/``or``: elementwise over arrays too."""
    import ast

    tree = ast.parse(source.strip(), mode="eval")
    return not any(isinstance(n, (ast.IfExp, ast.BoolOp)) for n in ast.walk(tree))


def _widths_param(name, value, error, what):
    """``(count, widths or None)`` from a count or a list of widths."""
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) > MAX_PORTS:
            raise error(name, f"at most {MAX_PORTS} {what}s, got {len(value)}")
        widths = [as_int(name, w, minimum=1) for w in value]
        if not widths:
            raise error(name, f"needs at least one {what}")
        return len(widths), widths
    if isinstance(value, bool):
        raise error(name, f"expected a count or a list of widths, got {value!r}")
    return as_port_count(name, value), None


def _routing(block, D):
    m = D.shape[1]
    block.set_model(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((D.shape[0], 0)), D)


@register
class Mux(LinearBlock):
    """Concatenate the inputs ``in1 ... inN`` into one vector.

    Ports
    -----
    in1 ... inN : any widths (or the widths given in ``inputs``).
    out : the sum of the input widths.

    Parameters
    ----------
    inputs : int or list of int
        Number of inputs (default 2), or the width of each input.

    Feedthrough
    -----------
    Every input to ``out``.

    Notes
    -----
    Linear (``y = D u`` with ``D`` the identity over the stacked inputs):
    fused by the compiler.
    """

    parameters = (Param("inputs", 2, "number of inputs, or list of their widths", "any"),)

    def setup(self):
        n, widths = _widths_param("inputs", self.params["inputs"], self.param_error, "input")
        names = [f"in{k + 1}" for k in range(n)]
        ins = dict(zip(names, widths)) if widths else names
        self.declare_ports(inputs=ins, outputs={"out": sum(widths) if widths else None})

    def output_widths(self, in_widths):
        if self.declared_outputs["out"] is not None:
            return dict(self.declared_outputs)
        ws = list(in_widths.values())
        return {"out": None if None in ws else sum(ws)}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        _routing(self, np.eye(out_widths["out"]))


@register
class Demux(LinearBlock):
    """Split the input vector into ``out1 ... outN``, in order.

    Ports
    -----
    in : the sum of the output widths.
    out1 ... outN : equal parts of the input, or the widths in ``outputs``.

    Parameters
    ----------
    outputs : int or list of int
        Number of equal parts (default 2; the input width must be a
        multiple), or the width of each output.

    Feedthrough
    -----------
    ``in`` to every output.

    Notes
    -----
    Linear (``y = D u``, ``D`` the identity split by rows): fused by the
    compiler.
    """

    parameters = (Param("outputs", 2, "number of equal parts, or list of widths", "any"),)

    def setup(self):
        n, widths = _widths_param("outputs", self.params["outputs"], self.param_error, "output")
        self.n_out, self.widths = n, widths
        names = [f"out{k + 1}" for k in range(n)]
        outs = dict(zip(names, widths)) if widths else names
        self.declare_ports(inputs={"in": sum(widths) if widths else None}, outputs=outs)

    def output_widths(self, in_widths):
        if self.widths is not None:
            return dict(self.declared_outputs)
        w = in_widths["in"]
        if w is None:
            return {name: None for name in self.declared_outputs}
        if w % self.n_out:
            raise DiagramError(f"width {w} cannot be split into {self.n_out} equal parts",
                               port="in")
        return {name: w // self.n_out for name in self.declared_outputs}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        _routing(self, np.eye(in_widths["in"]))


@register
class Selector(LinearBlock):
    """Pick elements of the input vector: ``y = u[indices]``.

    Ports
    -----
    in : any width larger than every index.
    out : width ``len(indices)``.

    Parameters
    ----------
    indices : list of int
        0-based positions in the input, in output order; repeats allowed.
        Required.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    Linear (``D`` is a 0/1 selection matrix): fused by the compiler.
    """

    parameters = (Param("indices", REQUIRED, "0-based input positions, in output order", "vector"),)

    def setup(self):
        value = self.params["indices"]
        if np.ndim(value) == 0:
            value = [value]
        self.indices = [as_int("indices", i, minimum=0) for i in np.asarray(value).ravel()] \
            if np.ndim(value) == 1 else None
        if not self.indices:
            raise self.param_error("indices", f"expected a non-empty list of indices, "
                                   f"got {self.params['indices']!r}")
        self.declare_ports(inputs=["in"], outputs={"out": len(self.indices)})

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        bad = [i for i in self.indices if i >= w]
        if bad:
            raise self.param_error("indices", f"index {bad[0]} is out of range for an input "
                                   f"of width {w}")
        D = np.zeros((len(self.indices), w))
        D[np.arange(len(self.indices)), self.indices] = 1.0
        _routing(self, D)
