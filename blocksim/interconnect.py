"""The linear model of a compiled plan, assembled block by block and closed algebraically.

Every block of a plan is, near an operating point, a linear map from its own
states and inputs to its own derivatives and outputs::

    dx_b = A_b x_b + B_b u_b,        y_b = C_b x_b + D_b u_b.

A linear block gives its matrices exactly (``linear_model()``); for any other
block :func:`difference_jacobian` takes them by central differences of its
``output``/``derivative`` at the operating point, its modes held.
:class:`Interconnection` places the blocks' matrices in the plan's layout
(states ``x``, signals ``s``, external inputs ``d``)::

    dx = Ax x + Bs s + Ex d,          s = Cx x + Ms s + Es d,

where ``u_b`` are columns of ``s`` (the signals driving the block's inputs), and
closes the wiring by one linear solve, ``s = (I - Ms)^-1 (Cx x + Es d)``. In the
plan's signal order (evaluation order) ``Ms`` is strictly lower triangular
unless the plan solves algebraic loops, so the solve is a forward substitution
(no rounding beyond the products themselves); otherwise it is an LU solve,
refused when ``I - Ms`` is singular (a loop gain of exactly 1).
"""

from __future__ import annotations

import numpy as np

from .compile.linear_ops import assemble
from .errors import DiagramError
from .model import PortRef

__all__ = ["COND_LIMIT", "Interconnection", "difference_jacobian"]

COND_LIMIT = 1e12
"""Condition number of ``I - Ms`` past which the interconnection counts as singular."""


def difference_jacobian(block, t, x, u, work, rel_step):
    """Central-difference Jacobian of one block's derivatives and outputs.

    Parameters
    ----------
    block : Block
        A configured block; its ``output`` (and ``derivative`` when it has
        states) are called with fresh arrays, its ``work`` (modes) as it is.
    t : float
        Time, s.
    x : ndarray, shape (n,)
        The block's states at the operating point.
    u : sequence of ndarray
        Its inputs there, one array per input port (declaration order).
    work : object
        Its run-time memory.
    rel_step : float
        Relative step: variable ``j`` moves by ``rel_step * max(1, |z_j|)``.

    Returns
    -------
    A, B, C, D : ndarray
        Shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``: ``m`` the
        stacked input width, ``p`` the stacked output width (declaration
        order), as in :class:`~blocksim.blocks.base.LinearModel`.
    """
    x0 = np.array(x, dtype=float).reshape(-1)
    widths_in = [np.asarray(a).size for a in u]
    widths_out = list(block.outputs.values())
    n, m, p = x0.size, int(sum(widths_in)), int(sum(widths_out))
    z0 = np.concatenate([x0] + [np.asarray(a, dtype=float).reshape(-1) for a in u])
    cuts = np.cumsum([n] + widths_in)[:-1]

    def f(z):
        xv, *uv = np.split(z, cuts)
        yv = [np.zeros(w) for w in widths_out]
        block.output(t, xv, tuple(uv), tuple(yv), work)
        dx = np.zeros(n)
        if n:
            block.derivative(t, xv, tuple(uv), dx, work)
        return np.concatenate([dx] + yv)

    J = np.zeros((n + p, n + m))
    for j in range(n + m):
        h = rel_step * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (f(zp) - f(zm)) / (zp[j] - zm[j])
    f(z0)   # leave the block's memory as at the operating point
    return J[:n, :n], J[:n, n:], J[n:, :n], J[n:, n:]


class Interconnection:
    """The blocks' linear models over a plan's layout, and their closure.

    Parameters
    ----------
    plan : Plan
        The compiled plan whose states and signals index the matrices.
    n_external : int
        Number of external inputs ``d`` (the linearization inputs).
    """

    def __init__(self, plan, n_external):
        self.plan = plan
        self.n, self.N, self.m = plan.n_states, plan.n_signals, int(n_external)
        self._parts = {key: ([], [], []) for key in ("Ax", "Bs", "Ex", "Cx", "Ms", "Es")}

    # -- where a block's variables sit ------------------------------------------------
    def state_index(self, name):
        """Indices of block ``name``'s states in ``x``."""
        sl = self.plan.state_slices[name]
        return np.arange(sl.start, sl.stop)

    def input_index(self, name):
        """Indices in ``s`` of the signals driving ``name``'s stacked inputs."""
        plan = self.plan
        cols = [np.arange(plan.signal_slices[plan.drivers[PortRef(name, p)]].start,
                          plan.signal_slices[plan.drivers[PortRef(name, p)]].stop)
                for p in plan.diagram.blocks[name].inputs]
        return np.concatenate(cols) if cols else np.zeros(0, dtype=int)

    def output_index(self, name):
        """Indices in ``s`` of ``name``'s stacked outputs."""
        plan = self.plan
        rows = [np.arange(plan.signal_slices[PortRef(name, p)].start,
                          plan.signal_slices[PortRef(name, p)].stop)
                for p in plan.diagram.blocks[name].outputs]
        return np.concatenate(rows) if rows else np.zeros(0, dtype=int)

    # -- filling ---------------------------------------------------------------------
    def _put(self, key, mat, rows, cols):
        mat = np.asarray(mat, dtype=float)
        if not mat.size:
            return
        rr, cc = np.nonzero(mat)
        r, c, v = self._parts[key]
        r.append(rows[rr])
        c.append(cols[cc])
        v.append(mat[rr, cc])

    def add_block(self, name, A, B, C, D):
        """Block ``name``'s ``(A, B, C, D)`` over its own states, stacked inputs and outputs."""
        xs, us, ys = self.state_index(name), self.input_index(name), self.output_index(name)
        self._put("Ax", A, xs, xs)
        self._put("Bs", B, xs, us)
        self._put("Cx", C, ys, xs)
        self._put("Ms", D, ys, us)

    def add_external(self, name, E, offset):
        """``y_name += E d[offset:offset + E.shape[1]]``: an external input reaching an output."""
        E = np.asarray(E, dtype=float)
        self._put("Es", E, self.output_index(name), offset + np.arange(E.shape[1]))

    def _matrix(self, key, shape):
        r, c, v = self._parts[key]
        if not r:
            return assemble(np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0), shape)
        return assemble(np.concatenate(r), np.concatenate(c), np.concatenate(v), shape)

    # -- closing ---------------------------------------------------------------------
    def close(self, out_rows):
        """``(A, B, C, D)`` from ``d`` to the signals ``s[out_rows]``.

        Parameters
        ----------
        out_rows : ndarray of int, shape (p,)
            Signal indices of the outputs.

        Returns
        -------
        A, B, C, D : ndarray
            Shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.

        Raises
        ------
        DiagramError
            ``I - Ms`` is singular: a loop of direct feedthrough with gain 1
            at the operating point.
        """
        n, N, m = self.n, self.N, self.m
        Ms = self._matrix("Ms", (N, N))
        rhs = np.hstack([_dense(self._matrix("Cx", (N, n))), _dense(self._matrix("Es", (N, m)))])
        S = _solve_unit(Ms, rhs, self._loop_names)
        Sx, Sd = S[:, :n], S[:, n:]
        Bs = self._matrix("Bs", (n, N))
        A = _dense(self._matrix("Ax", (n, n))) + _dense(Bs @ Sx)
        B = _dense(self._matrix("Ex", (n, m))) + _dense(Bs @ Sd)
        rows = np.asarray(out_rows, dtype=int)
        return A, B, Sx[rows], Sd[rows]

    def _loop_names(self, Ms):
        """The output ports on cycles of ``Ms`` (the algebraic loops), as text."""
        import networkx as nx
        import scipy.sparse as sp

        coo = sp.coo_matrix(Ms)
        g = nx.DiGraph()
        g.add_edges_from(zip(coo.col.tolist(), coo.row.tolist()))
        owner = {}
        for ref, sl in self.plan.signal_slices.items():
            for i in range(sl.start, sl.stop):
                owner[i] = str(ref)
        names = set()
        for comp in nx.strongly_connected_components(g):
            if len(comp) > 1 or any(g.has_edge(i, i) for i in comp):
                names.update(owner[i] for i in comp)
        return sorted(names)


def _dense(mat):
    return mat if isinstance(mat, np.ndarray) else mat.toarray()


def _solve_unit(Ms, rhs, loop_names):
    """``(I - Ms)^-1 rhs``: forward substitution when ``Ms`` is strictly lower triangular.

    ``loop_names(Ms)`` names the ports of the loops for the error message.
    """
    import scipy.sparse as sp
    from scipy.linalg import solve_triangular

    N = rhs.shape[0]
    if N == 0:
        return rhs
    dense = isinstance(Ms, np.ndarray)
    upper = np.count_nonzero(np.triu(Ms)) if dense else sp.triu(Ms).nnz
    K = np.eye(N) - Ms if dense else (sp.identity(N, format="csr") - Ms).tocsr()
    if upper == 0:
        if dense:
            return solve_triangular(K, rhs, lower=True, unit_diagonal=True)
        from scipy.sparse.linalg import spsolve_triangular
        return spsolve_triangular(K, rhs, lower=True, unit_diagonal=True)
    Kd = _dense(K)
    cond = np.linalg.cond(Kd)
    if not np.isfinite(cond) or cond > COND_LIMIT:
        raise DiagramError(
            f"the linearized algebraic loop [{', '.join(loop_names(Ms))}] is singular: I - D "
            f"of its direct feedthrough has no inverse at the operating point (condition "
            f"number {cond:.3g}); the loop gain is 1")
    return np.linalg.solve(Kd, rhs)
