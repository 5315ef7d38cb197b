"""Fused linear operations ``out = M @ buf`` with no allocation per call."""

from __future__ import annotations

import numpy as np

__all__ = ["LinearOp", "DENSE_LIMIT", "SMALL", "assemble"]

DENSE_LIMIT = 4096
"""Largest ``rows * used columns`` evaluated as a dense product."""


SMALL = 65536
"""Matrices with at most this many entries are assembled dense (no scipy.sparse)."""


class LinearOp:
    """A matrix applied to the plan's buffer.

    Parameters
    ----------
    matrix : ndarray or scipy.sparse matrix, shape (rows, n_buf)
        Coefficients over the whole buffer ``[states | signals]``. Products
        with at most :data:`DENSE_LIMIT` entries over the used columns are
        evaluated dense, others with scipy's CSR kernel.
    """

    def __init__(self, matrix):
        self.shape = matrix.shape
        self.csr = None
        if isinstance(matrix, np.ndarray):
            used = np.flatnonzero(np.any(matrix != 0, axis=0))
            self.nnz = int(np.count_nonzero(matrix))
            self.c0, self.c1 = (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
            if matrix.shape[0] * (self.c1 - self.c0) <= DENSE_LIMIT:
                self.dense = np.ascontiguousarray(matrix[:, self.c0:self.c1])
                return
            import scipy.sparse as sp
            matrix = sp.csr_matrix(matrix)
        m = matrix.tocsr()
        m.sum_duplicates()
        m.eliminate_zeros()
        self.nnz = m.nnz
        if m.nnz:
            self.c0, self.c1 = int(m.indices.min()), int(m.indices.max()) + 1
        else:
            self.c0 = self.c1 = 0
        self.dense = None
        if m.shape[0] * (self.c1 - self.c0) <= DENSE_LIMIT:
            self.dense = np.ascontiguousarray(m[:, self.c0:self.c1].toarray())
        self.csr = m

    @classmethod
    def from_triplets(cls, rows, cols, vals, shape):
        """From coordinates (duplicates add up), dense when the matrix is small."""
        return cls(assemble(rows, cols, vals, shape))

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


def assemble(rows, cols, vals, shape, dense=None):
    """A dense ndarray (by default when at most :data:`SMALL` entries) or a scipy CSR matrix."""
    if dense is None:
        dense = shape[0] * shape[1] <= SMALL
    if dense:
        out = np.zeros(shape)
        np.add.at(out, (rows, cols), vals)
        return out
    import scipy.sparse as sp
    return sp.csr_matrix((vals, (rows, cols)), shape=shape)
