"""Fused linear operations ``out = M @ buf`` with no allocation per call."""

from __future__ import annotations

import numpy as np

__all__ = ["LinearOp", "DENSE_LIMIT"]

DENSE_LIMIT = 4096
"""Largest ``rows * used columns`` evaluated as a dense product."""


class LinearOp:
    """A sparse matrix applied to the plan's buffer.

    Parameters
    ----------
    matrix : scipy.sparse matrix, shape (rows, n_buf)
        Coefficients over the whole buffer ``[states | signals]``.
    """

    def __init__(self, matrix):
        m = matrix.tocsr()
        m.sum_duplicates()
        m.eliminate_zeros()
        self.shape = m.shape
        self.nnz = m.nnz
        if m.nnz:
            self.c0, self.c1 = int(m.indices.min()), int(m.indices.max()) + 1
        else:
            self.c0 = self.c1 = 0
        self.dense = None
        if m.shape[0] * (self.c1 - self.c0) <= DENSE_LIMIT:
            self.dense = np.ascontiguousarray(m[:, self.c0:self.c1].toarray())
        self.csr = m

    def bind(self, buf, out):
        """A callable ``apply(t, x, u, y, w)`` computing ``out[:] = M @ buf``.

        The arguments are ignored: they let the callable stand in the output
        pass beside block stages ``output(t, x, u, y, work)``. ``buf`` and ``out`` must stay the same arrays
        for the callable's life.
        """
        if self.nnz == 0:
            def apply(t=None, x=None, u=None, y=None, w=None):
                out.fill(0.0)
            return apply
        if self.dense is not None:
            dense, view = self.dense, buf[self.c0:self.c1]
            dot = np.dot

            def apply(t=None, x=None, u=None, y=None, w=None):
                dot(dense, view, out=out)
            return apply
        from scipy.sparse._sparsetools import csr_matvec

        m = self.csr
        rows, cols = m.shape
        indptr, indices, data = m.indptr, m.indices, m.data

        def apply(t=None, x=None, u=None, y=None, w=None):
            out.fill(0.0)
            csr_matvec(rows, cols, indptr, indices, data, buf, out)
        return apply

    def matrix(self):
        """The coefficients as a scipy CSR matrix."""
        return self.csr
