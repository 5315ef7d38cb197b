"""Shared machinery of linear time-invariant blocks.

A :class:`LinearBlock` stores its :class:`~blocksim.blocks.base.LinearModel`
once its widths are known and evaluates it directly on the unfused path; the
compiler reads the same matrices to fuse neighbouring linear blocks.
"""

from __future__ import annotations

import numpy as np

from .base import Block, LinearModel

__all__ = ["LinearBlock", "tf_to_ss"]


class LinearBlock(Block):
    """A block defined by ``x' = A x + B u``, ``y = C x + D u``.

    Subclasses call :meth:`set_model` from :meth:`configure` (or
    :meth:`setup` when the widths are fixed by the parameters).
    """

    _model: LinearModel | None = None

    def set_model(self, A, B, C, D, x0=None):
        """Store the matrices (and initial state) of the block."""
        self._model = LinearModel(A, B, C, D)
        n = self._model.A.shape[0] if self._model.A.size else 0
        if self._model.A.size == 0:
            self._model.A = np.zeros((0, 0))
        self.n_states = n
        self.x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(n)

    def linear_model(self):
        return self._model

    def _stack(self, u):
        return u[0] if len(u) == 1 else np.concatenate(u)

    def output(self, t, x, u, y, work):
        m = self._model
        val = m.D @ self._stack(u) if m.D.size else np.zeros(m.C.shape[0])
        if self.n_states:
            val = val + m.C @ x
        k = 0
        for arr in y:
            arr[:] = val[k:k + arr.size]
            k += arr.size

    def derivative(self, t, x, u, dx, work):
        m = self._model
        dx[:] = m.A @ x
        if m.B.size:
            dx += m.B @ self._stack(u)


def tf_to_ss(num, den):
    """Controllable canonical realization of a proper SISO transfer function.

    Parameters
    ----------
    num, den : array_like, 1-D
        Coefficients in descending powers of ``s``; ``den[0] != 0`` and
        ``len(num) <= len(den)``.

    Returns
    -------
    A, B, C, D : ndarray
        Shapes ``(n, n)``, ``(n, 1)``, ``(1, n)``, ``(1, 1)`` with
        ``n = len(den) - 1``; the same form as ``scipy.signal.tf2ss``.
    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    D = np.array([[num[0]]])
    A = np.zeros((n, n))
    if n:
        A[0, :] = -den[1:]
        A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    C = (num[1:] - num[0] * den[1:]).reshape(1, n)
    return A, B, C, D
