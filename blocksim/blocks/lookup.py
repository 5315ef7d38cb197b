"""Lookup tables of an input signal: Lookup1D and Lookup2D.

A table is piecewise: the *cell* of the input (between which breakpoints it
lies) is the block's mode, watched by witnesses on the cell's two
boundaries, so every kink (linear interpolation) or jump (nearest, previous,
next) is located as a zero crossing; within a solver step the cell's affine
piece is extended (see the block contract in :mod:`blocksim.blocks.base`).
Both compute a batch of runs of the same table at once (``batched``).
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError, SimulationError
from .base import REQUIRED, Block, Param, register
from .checks import as_matrix, as_vector
from .modes import at_least, at_least_line

__all__ = ["Lookup1D", "Lookup2D"]

_INTERPOLATION = ("linear", "nearest", "previous", "next")
_EXTRAPOLATION = ("clip", "linear", "error")


def _breakpoints(block, name):
    x = as_vector(name, block.params[name])
    if x.size < 2:
        raise block.param_error(name, f"needs at least 2 breakpoints, got {x.size}")
    if np.any(np.diff(x) <= 0):
        raise block.param_error(name, "breakpoints must be strictly increasing")
    return x


def _choice(block, name, options):
    value = block.params[name]
    if value not in options:
        raise block.param_error(name, f"expected one of {options}, got {value!r}")
    return value


class _Cells:
    """Cells of one axis: boundaries ``b``, and per cell an affine piece.

    Cell ``k`` is ``[b[k-1], b[k])`` (``side="right"``) or ``(b[k-1], b[k]]``
    (``side="left"``), with ``b[-1] = -inf`` and ``b[n] = +inf``.
    """

    def __init__(self, boundaries, side):
        self.b = np.asarray(boundaries, dtype=float)
        self.side = side
        self.lo = np.concatenate([[-np.inf], self.b])
        self.hi = np.concatenate([self.b, [np.inf]])

    def cell(self, v):
        return np.searchsorted(self.b, v, side=self.side)

    def witness(self, v, k, out):
        """Two witnesses per element: above the cell's top / below its bottom (the
        last axis of ``v``, ``k`` and ``out``: the elements of a run)."""
        n = v.shape[-1]
        hi, lo = self.hi[k], self.lo[k]
        if self.side == "right":
            out[..., :n] = np.where(np.isfinite(hi), at_least(v, hi), -1.0)
            out[..., n:] = np.where(np.isfinite(lo), lo - v, -1.0)
        else:
            out[..., :n] = np.where(np.isfinite(hi), v - hi, -1.0)
            out[..., n:] = np.where(np.isfinite(lo), at_least(lo, v), -1.0)


def _linear_axis(x, extrapolation):
    """Cells of a linear axis and, per cell, ``(segment index, clamp)``.

    ``clamp`` is ``-1``/``+1`` where the coordinate is held at the first/last
    breakpoint (clip extrapolation), 0 where it is free.
    """
    n = x.size
    if extrapolation == "clip":
        seg = np.concatenate([[0], np.arange(n - 1), [n - 2]])
        clamp = np.concatenate([[-1], np.zeros(n - 1, dtype=int), [1]])
        return _Cells(x, "right"), seg, clamp
    return _Cells(x[1:-1], "right"), np.arange(n - 1), np.zeros(n - 1, dtype=int)


def _fraction(x, seg, clamp, v):
    """Position ``(v - x[i]) / (x[i+1] - x[i])`` on segment ``i = seg``, or 0/1 if clamped."""
    t = (v - x[seg]) / (x[seg + 1] - x[seg])
    return np.where(clamp < 0, 0.0, np.where(clamp > 0, 1.0, t))


def _check_range(block, axes, t):
    """Raise where an input is outside its axis (in a batch, ``(M, width)`` inputs:
    the error's ``run`` is the first run outside)."""
    for name, x, v in axes:
        outside = (v < x[0]) | (v > x[-1])
        if np.any(outside):
            bad = v[outside][0]
            err = SimulationError(f"input {bad:.10g} is outside the table's {name} range "
                                  f"[{x[0]:.10g}, {x[-1]:.10g}] (extrapolation: error)",
                                  time=t)
            if v.ndim == 2:
                err.run = int(np.flatnonzero(outside.any(axis=1))[0])
            raise err


def _cell_witness_lines(k, side, v, bottom, top, above, below):
    """Kernel lines of :meth:`_Cells.witness` for one element: ``bottom`` and ``top``
    the sources of the cell's bounds (infinite at the ends)."""
    d_up, d_down = k.local("wu"), k.local("wd")
    if side == "right":
        at_least_line(k, d_up, f"{v} - {top}")
        k.line(f"{d_down} = {bottom} - {v}")
    else:
        k.line(f"{d_up} = {v} - {top}")
        at_least_line(k, d_down, f"{bottom} - {v}")
    k.line(f"{above} = -1.0 if math.isinf({top}) else {d_up}")
    k.line(f"{below} = -1.0 if math.isinf({bottom}) else {d_down}")


def _search(side):
    return "cell_right" if side == "right" else "cell_left"


_SEARCH = {"cell_right": "blocksim.blocks.table_kernels:cell_right",
           "cell_left": "blocksim.blocks.table_kernels:cell_left"}


def _axis_rows(x, cells, seg, clamp):
    """An axis of Lookup2D per cell, packed: bottom, top, segment, clamp, ``x[seg]``,
    ``x[seg + 1]`` (one array per axis)."""
    return np.ascontiguousarray(np.vstack([cells.lo, cells.hi, seg, clamp, x[seg],
                                           x[seg + 1]]).astype(float))


class _Cell:
    """Per-run memory of a lookup block: the cell index per element and axis (a batch
    of ``M`` runs: per run too, ``(M, width)``, or ``(2, M, width)`` over two axes)."""

    __slots__ = ("k",)

    def __init__(self, shape):
        self.k = np.zeros(shape, dtype=np.intp)


@register
class Lookup1D(Block):
    """One-dimensional lookup table ``y = f(u)`` through the points ``(x_i, y_i)``.

    Ports
    -----
    in : any width (elementwise).
    out : same width.

    Parameters
    ----------
    x : array_like, shape (n,)
        Breakpoints, strictly increasing, ``n >= 2`` (input units). Required.
    y : array_like, shape (n,)
        Table values at the breakpoints (output units). Required.
    interpolation : str, default "linear"
        ``"linear"``; ``"nearest"`` (the value of the nearest breakpoint, a
        midpoint going up); ``"previous"`` (of the largest ``x_i <= u``);
        ``"next"`` (of the smallest ``x_i >= u``).
    extrapolation : str, default "clip"
        Outside ``[x_0, x_{n-1}]``: ``"clip"`` (the end values),
        ``"linear"`` (the end segments extended; linear interpolation only)
        or ``"error"`` (the run stops with an error naming the block).

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    ``linear`` with ``clip`` is ``numpy.interp``. The cell of the input is
    the mode; its boundaries (the breakpoints, or the midpoints for
    ``nearest``) are watched by two witnesses per element, so kinks and
    jumps are located as zero crossings.
    """

    memoryless_modes = True
    batched = True

    parameters = (
        Param("x", REQUIRED, "breakpoints (n,), strictly increasing", "vector"),
        Param("y", REQUIRED, "table values at the breakpoints (n,)", "vector"),
        Param("interpolation", "linear", "linear, nearest, previous or next", "str"),
        Param("extrapolation", "clip", "outside the breakpoints: clip, linear or error", "str"),
    )

    def setup(self):
        x = _breakpoints(self, "x")
        y = as_vector("y", self.params["y"], size=x.size)
        interp = _choice(self, "interpolation", _INTERPOLATION)
        extrap = _choice(self, "extrapolation", _EXTRAPOLATION)
        if extrap == "linear" and interp != "linear":
            raise self.param_error("extrapolation", f"linear extrapolation needs linear "
                                   f"interpolation, got {interp!r}")
        self.x, self.y, self.interpolation, self.extrapolation = x, y, interp, extrap
        if interp == "linear":
            self.cells, seg, clamp = _linear_axis(x, extrap)
            slope = np.diff(y) / np.diff(x)
            s = np.where(clamp == 0, slope[seg], 0.0)
            free = y[seg] - slope[seg] * x[seg]
            base = np.where(clamp < 0, y[0], np.where(clamp > 0, y[-1], free))
            self.slope, self.intercept = s, base
        else:
            if interp == "nearest":
                self.cells = _Cells(0.5 * (x[:-1] + x[1:]), "right")
            elif interp == "previous":
                self.cells = _Cells(x[1:], "right")
            else:
                self.cells = _Cells(x[:-1], "left")
            self.slope, self.intercept = np.zeros(x.size), y.copy()
        self._rows = np.ascontiguousarray(np.vstack([
            np.broadcast_to(self.intercept, self.cells.lo.shape),
            np.broadcast_to(self.slope, self.cells.lo.shape), self.cells.lo, self.cells.hi]))
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        self.n_witnesses = 2 * in_widths["in"] if self.cells.b.size else 0

    def start(self, t0):
        return _Cell(self.inputs["in"])

    def start_batch(self, t0, runs):
        return _Cell((len(runs), self.inputs["in"]))

    def witness(self, t, x, u, work, w):
        self.cells.witness(u[0], work.k, w)

    def update_mode(self, t, x, u, work):
        work.k[:] = self.cells.cell(u[0])
        return False

    def mode_arrays(self, work):
        return (work.k,)

    def output(self, t, x, u, y, work):
        v = u[0]
        if self.extrapolation == "error":
            _check_range(self, [("x", self.x, v)], t)
        k = work.k
        y[0][:] = self.intercept[k] + self.slope[k] * v

    kernel_functions = _SEARCH

    def kernel(self, k):
        # numba: the cells are the packed memory (update_mode is the driver's), the
        # affine pieces and the cells' bounds packed arrays; extrapolation "error":
        # NaN outside the table, where the method raises (see KernelWriter.error_as_nan)
        if k.dialect != "numba" or k.what not in ("output", "witness"):
            return False
        cell, tab = k.memory(0), k.memory(1)
        w, side = self.inputs["in"], self.cells.side
        bounds = None
        if self.extrapolation == "error" and k.what == "output":
            k.error_as_nan()
            bounds = (k.param(self.x[0]), k.param(self.x[-1]))
        for i in range(w):
            v = k.u("in", i)
            c = f"{cell}[{i}]"
            if k.what == "witness":
                _cell_witness_lines(k, side, v, f"{tab}[2, {c}]", f"{tab}[3, {c}]",
                                    k.w(i), k.w(w + i))
                continue
            if not k.locked:        # the cell chosen at this evaluation
                c = k.local("c")
                k.line(f"{c} = {_search(side)}({tab}[3], {v})")
            value = f"{tab}[0, {c}] + {tab}[1, {c}] * {v}"
            if bounds is not None:       # (the method's test: NaN is inside)
                value = f"math.nan if {v} < {bounds[0]} or {v} > {bounds[1]} else {value}"
            k.line(f"{k.y('out', i)} = {value}")
        return True

    def kernel_pack(self, work, room):
        # the cell, and per cell the piece and its bounds (rows: intercept, slope,
        # bottom, top)
        return (work.k, self._rows)


@register
class Lookup2D(Block):
    """Two-dimensional lookup table ``z = f(u1, u2)``, bilinear.

    Ports
    -----
    in1 : width ``w`` (or 1, broadcast). The first coordinate (along ``x``).
    in2 : width ``w`` (or 1, broadcast). The second coordinate (along ``y``).
    out : width ``w``, the wider input.

    Parameters
    ----------
    x : array_like, shape (n,)
        Breakpoints of the first coordinate, strictly increasing, ``n >= 2``.
        Required.
    y : array_like, shape (m,)
        Breakpoints of the second coordinate, strictly increasing,
        ``m >= 2``. Required.
    z : array_like, shape (n, m)
        Table: ``z[i][j]`` is the value at ``(x_i, y_j)``. Required.
    extrapolation : str, default "clip"
        Outside the grid: ``"clip"`` (each coordinate held at the grid's
        edge), ``"linear"`` (the edge cells extended) or ``"error"``.

    Feedthrough
    -----------
    Both inputs to ``out``.

    Notes
    -----
    Inside a cell ``[x_i, x_{i+1}] x [y_j, y_{j+1}]`` the output is the
    bilinear interpolant of its four corners, as
    ``scipy.interpolate.RegularGridInterpolator`` (method ``"linear"``)
    computes it. The cell along each axis is a mode, watched by two
    witnesses per element and axis: crossing a grid line (a kink) is located
    as a zero crossing.
    """

    memoryless_modes = True
    batched = True

    parameters = (
        Param("x", REQUIRED, "breakpoints of the first input (n,), increasing", "vector"),
        Param("y", REQUIRED, "breakpoints of the second input (m,), increasing", "vector"),
        Param("z", REQUIRED, "table (n, m): z[i][j] at (x[i], y[j])", "matrix"),
        Param("extrapolation", "clip", "outside the grid: clip, linear or error", "str"),
    )

    def setup(self):
        self.x = _breakpoints(self, "x")
        self.y = _breakpoints(self, "y")
        self.z = as_matrix("z", self.params["z"], shape=(self.x.size, self.y.size))
        self.extrapolation = _choice(self, "extrapolation", _EXTRAPOLATION)
        self.axes = [_linear_axis(a, self.extrapolation) for a in (self.x, self.y)]
        self._z = np.ascontiguousarray(self.z, dtype=float)
        self._rows = [_axis_rows(a, *ax) for a, ax in zip((self.x, self.y), self.axes)]
        self.declare_ports(inputs=["in1", "in2"], outputs=["out"])

    def output_widths(self, in_widths):
        known = [w for w in in_widths.values() if w is not None]
        if None in in_widths.values():
            known = [w for w in known if w != 1]
        return {"out": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        for port in ("in1", "in2"):
            if in_widths[port] not in (1, w):
                raise DiagramError(f"width {in_widths[port]} does not match the output "
                                   f"width {w}", port=port)
        self.width = w
        self.n_witnesses = 4 * w

    def _coords(self, u):
        return [np.broadcast_to(v, v.shape[:-1] + (self.width,)) for v in u]

    def start(self, t0):
        return _Cell((2, self.width))

    def start_batch(self, t0, runs):
        return _Cell((2, len(runs), self.width))

    def witness(self, t, x, u, work, w):
        n = 2 * self.width
        for a, (v, (cells, _, _)) in enumerate(zip(self._coords(u), self.axes)):
            cells.witness(v, work.k[a], w[..., a * n:(a + 1) * n])

    def update_mode(self, t, x, u, work):
        for a, (v, (cells, _, _)) in enumerate(zip(self._coords(u), self.axes)):
            work.k[a] = cells.cell(v)
        return False

    def mode_arrays(self, work):
        return (work.k,)

    def output(self, t, x, u, y, work):
        v1, v2 = self._coords(u)
        if self.extrapolation == "error":
            _check_range(self, [("x", self.x, v1), ("y", self.y, v2)], t)
        (_, s1, c1), (_, s2, c2) = self.axes
        k1, k2 = work.k
        i, j = s1[k1], s2[k2]
        tx = _fraction(self.x, i, c1[k1], v1)
        ty = _fraction(self.y, j, c2[k2], v2)
        z = self.z
        y[0][:] = ((1 - tx) * (1 - ty) * z[i, j] + tx * (1 - ty) * z[i + 1, j]
                   + (1 - tx) * ty * z[i, j + 1] + tx * ty * z[i + 1, j + 1])

    kernel_functions = {"cell_right": _SEARCH["cell_right"],
                        "lookup2_value": "blocksim.blocks.table_kernels:lookup2_value"}

    def kernel(self, k):
        # numba: as Lookup1D's, over both axes
        if k.dialect != "numba" or k.what not in ("output", "witness"):
            return False
        cell, z, axes = k.memory(0), k.memory(1), (k.memory(2), k.memory(3))
        w = self.width
        bounds = None
        if self.extrapolation == "error" and k.what == "output":
            k.error_as_nan()
            bounds = [(k.param(a[0]), k.param(a[-1])) for a in (self.x, self.y)]
        for i in range(w):
            vs = [k.u(p, i if self.inputs[p] == w else 0) for p in ("in1", "in2")]
            cells = [f"{cell}[{a}, {i}]" for a in range(2)]
            if k.what == "witness":
                for a, ax in enumerate(axes):
                    _cell_witness_lines(k, "right", vs[a], f"{ax}[0, {cells[a]}]",
                                        f"{ax}[1, {cells[a]}]", k.w(2 * a * w + i),
                                        k.w(2 * a * w + w + i))
                continue
            if not k.locked:
                cells = [k.local("c"), k.local("c")]
                for a, ax in enumerate(axes):
                    k.line(f"{cells[a]} = cell_right({ax}[1], {vs[a]})")
            value = (f"lookup2_value({z}, {axes[0]}, {axes[1]}, {cells[0]}, {cells[1]}, "
                     f"{vs[0]}, {vs[1]})")
            if bounds is not None:
                outside = " or ".join(f"{v} < {lo} or {v} > {hi}"
                                      for v, (lo, hi) in zip(vs, bounds))
                value = f"math.nan if {outside} else {value}"
            k.line(f"{k.y('out', i)} = {value}")
        return True

    def kernel_pack(self, work, room):
        # the cells, the table and per axis one array of rows per cell
        return (work.k, self._z, self._rows[0], self._rows[1])
