"""Algebraic loops solved at every evaluation by Newton's method.

A loop stage (``algebraic_loops: solve``) whose blocks are not all fused
linear blocks is solved here. The unknowns are the loop's output signals
``y`` (one contiguous slice of the signal vector, the fused ports' rows
first); ``F(y)`` writes the guess into that slice, computes the loop's fused
rows from it (``D_loop y + c``, one product), then evaluates its other blocks
in sorted order (each block sees the outputs computed before it); the
residual is ``r(y) = y - F(y)``. The first guess is the last solution.

Jacobian
--------
``dF/dy`` follows the evaluation order by the chain rule. The fused rows'
part is exact: ``D_loop``, the fused blocks' own ``D`` coefficients on the
loop's signals. Each other block ``k`` contributes ``L_k``, the derivative of
its loop outputs with respect to its loop inputs, by forward differences of
that one block at the inputs it saw (``|P_k|`` calls of its ``output``, one
per loop entry it reads). With ``J`` the derivative of the loop's signals as
the evaluation leaves them (``D_loop`` for the fused rows, the identity for
the guesses not yet overwritten), block ``k`` sets ``J[O_k] = L_k J[P_k]``;
at the end ``dr/dy = I - J``. A Newton iteration thus costs one evaluation of
``F`` and ``sum_k |P_k|`` single-block calls, instead of ``1 + len(y)``
evaluations of the whole loop by differences of ``F``.
"""

from __future__ import annotations

import numpy as np

from ..errors import BlocksimError, SimulationError

__all__ = ["NewtonLoop", "COND_LIMIT"]

COND_LIMIT = 1e13
"""Condition number past which a Newton Jacobian counts as singular."""

_SQRT_EPS = float(np.sqrt(np.finfo(float).eps))


class NewtonLoop:
    """The output-pass callable of one Newton loop stage.

    Parameters
    ----------
    ports : list of PortRef
        The loop's output ports, in signal order.
    seg : ndarray, shape (n,)
        View of the signal vector holding the loop's signals.
    buf : ndarray
        The context's buffer ``[states | signals]`` (``seg`` is part of it).
    fused_op : LinearOp or None
        The loop's fused rows over ``buf`` (the first ``nf`` entries of
        ``seg``), or ``None`` when the loop has no fused block.
    d_loop : ndarray, shape (nf, n)
        The fused rows' coefficients on the loop's signals (exact).
    steps : list of (str, tuple)
        ``(block, (output, x, u, y, work))`` of the loop's other blocks.
    inputs, outputs : list of ndarray of int
        Per block of ``steps``: positions in ``seg`` of the loop signals it
        reads and of the loop ports it writes (sorted, unique).
    rtol, atol : float
        Convergence: ``|r_i| <= rtol |F_i(y)| + atol`` for every entry.
    max_iter : int
        Most Newton iterations per evaluation.

    Attributes
    ----------
    last : ndarray
        The last solution, the first guess of the next evaluation.
    iterations : int
        Newton iterations over all evaluations (statistics).
    evaluations : int
        Evaluations of ``F`` (the fused rows and every other block once).
    block_calls : int
        Single-block ``output`` calls of the Jacobians.
    """

    def __init__(self, ports, seg, buf, fused_op, d_loop, steps, inputs, outputs, rtol, atol,
                 max_iter):
        self.ports = ports
        self.seg = seg
        self.steps = steps
        self.inputs = [np.asarray(p, dtype=np.int64) for p in inputs]
        self.outputs = [np.asarray(p, dtype=np.int64) for p in outputs]
        self.rtol, self.atol, self.max_iter = rtol, atol, int(max_iter)
        n = seg.size
        self.d_loop = np.asarray(d_loop, dtype=float).reshape(-1, n)
        self.nf = self.d_loop.shape[0]
        self._fused_out = np.zeros(self.nf)
        self._fused = fused_op.bind(buf, self._fused_out) if fused_op is not None else None
        #: The loop inputs each block saw in the last evaluation of F.
        self._seen = [np.zeros(p.size) for p in self.inputs]
        self.last = np.zeros(n)
        self.y = np.zeros(n)
        self.r = np.zeros(n)
        self.iterations = 0
        self.evaluations = 0
        self.block_calls = 0

    def name(self):
        """``[a.out, b.out]``: the loop as its ports."""
        return "[" + ", ".join(str(p) for p in self.ports) + "]"

    def _evaluate(self, t, y):
        """Write ``F(y)`` into :attr:`seg`; note what each block read."""
        seg = self.seg
        seg[:] = y
        self.evaluations += 1
        if self._fused is not None:
            self._fused()
            seg[:self.nf] = self._fused_out
        name = None
        try:
            for (name, (fn, x, u, yv, w)), pos, seen in zip(self.steps, self.inputs, self._seen):
                seen[:] = seg[pos]
                fn(t, x, u, yv, w)
        except BlocksimError as exc:
            raise exc.located(block=name)
        except Exception as exc:
            raise SimulationError(f"output failed at t = {t:.10g} inside algebraic loop "
                                  f"{self.name()}: {type(exc).__name__}: {exc}",
                                  block=name, time=t) from exc

    def _block_jacobian(self, t, k):
        """``L_k``, shape ``(|O_k|, |P_k|)``: block ``k``'s loop outputs over its loop inputs.

        Forward differences at the inputs it saw in the last evaluation; the
        loop's signals and the block's outputs are left as that evaluation
        left them.
        """
        seg = self.seg
        name, (fn, x, u, yv, w) = self.steps[k]
        pos, out, seen = self.inputs[k], self.outputs[k], self._seen[k]
        now = seg[pos].copy()
        kept = [a.copy() for a in yv]
        base = seg[out].copy()
        L = np.zeros((out.size, pos.size))
        try:
            for j in range(pos.size):
                seg[pos] = seen
                v = seen[j]
                seg[pos[j]] = v + _SQRT_EPS * max(1.0, abs(v))
                h = seg[pos[j]] - v
                fn(t, x, u, yv, w)
                self.block_calls += 1
                L[:, j] = (seg[out] - base) / h
        except BlocksimError as exc:
            raise exc.located(block=name)
        finally:
            seg[pos] = now
            for a, b in zip(yv, kept):
                a[...] = b
        return L

    def _jacobian(self, t):
        """``dr/dy = I - dF/dy`` at the last evaluation (see the module docstring)."""
        n = self.seg.size
        J = np.eye(n)
        J[:self.nf] = self.d_loop
        for k, (pos, out) in enumerate(zip(self.inputs, self.outputs)):
            if out.size:
                J[out] = self._block_jacobian(t, k) @ J[pos] if pos.size else 0.0
        return np.eye(n) - J

    def __call__(self, t, x=None, u=None, yv=None, w=None):
        """Solve the loop at ``t``; leave the solution in :attr:`seg`."""
        seg, y, r = self.seg, self.y, self.r
        y[:] = self.last
        for it in range(self.max_iter + 1):
            self._evaluate(t, y)
            np.subtract(y, seg, out=r)
            if np.all(np.abs(r) <= self.rtol * np.abs(seg) + self.atol):
                self.last[:] = seg
                return
            if not np.all(np.isfinite(r)):
                raise self._failure(t, "gave a non-finite value", r)
            if it == self.max_iter:
                break
            self.iterations += 1
            jac = self._jacobian(t)
            cond = np.linalg.cond(jac)
            if not np.isfinite(cond) or cond > COND_LIMIT:
                raise self._failure(t, f"has a singular Jacobian (condition number "
                                       f"{cond:.3g})", r)
            y -= np.linalg.solve(jac, r)
        raise self._failure(t, f"did not converge in {self.max_iter} Newton iterations", r)

    def _failure(self, t, what, r):
        return SimulationError(
            f"algebraic loop {self.name()} {what} at t = {t:.10g}: residual "
            f"{float(np.max(np.abs(r))) if r.size else 0.0:.3g} (loop_rtol {self.rtol:g}, "
            f"loop_atol {self.atol:g})", time=t)
