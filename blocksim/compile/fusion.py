"""Closing a batch of fused linear blocks in time linear in its size.

A batch of fused linear ports satisfies ``y = D_int y + T buf``, where
``D_int`` (the ports' dependence on each other) is nilpotent: there is no
algebraic loop inside a batch. The closed form is ``y = (I - D_int)^-1 T buf``.
Summing the Neumann series ``T + D T + D^2 T + ...`` costs one sparse product
per link of the longest chain, quadratic for a chain of N blocks;
:func:`close_batch` instead substitutes row by row in a topological order of
``D_int``, so each row is built once from the rows it depends on: linear in
the number of non-zeros for a chain, and never worse than the series.
"""

from __future__ import annotations

import numpy as np

__all__ = ["close_batch"]


def close_batch(total, internal):
    """``(I - internal)^-1 @ total`` for a nilpotent sparse ``internal``.

    Parameters
    ----------
    total : scipy.sparse matrix, shape (n, m)
        ``T``: each port's dependence on the buffer outside the batch.
    internal : scipy.sparse matrix, shape (n, n)
        ``D_int``: ``internal[i, j]`` is the weight of port row ``j`` in row
        ``i``; nilpotent (its dependency graph has no cycle).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, m)

    Raises
    ------
    ValueError
        ``internal`` has a cycle (not nilpotent).
    """
    import scipy.sparse as sp

    D = sp.csr_matrix(internal)
    D.eliminate_zeros()
    T = sp.csr_matrix(total)
    n, m = T.shape
    # Kahn's algorithm on the edges j -> i (row i uses row j)
    deps = np.diff(D.indptr).astype(np.int64)
    users = sp.csc_matrix(D)
    ready = [i for i in range(n) if deps[i] == 0]
    order = []
    while ready:
        j = ready.pop()
        order.append(j)
        for i in users.indices[users.indptr[j]:users.indptr[j + 1]]:
            deps[i] -= 1
            if deps[i] == 0:
                ready.append(int(i))
    if len(order) != n:
        raise ValueError("the fused batch has a cycle")
    rows = [None] * n
    Tp, Ti, Tv = T.indptr, T.indices, T.data
    Dp, Di, Dv = D.indptr, D.indices, D.data
    for i in order:
        acc = dict(zip(Ti[Tp[i]:Tp[i + 1]].tolist(), Tv[Tp[i]:Tp[i + 1]].tolist()))
        for j, w in zip(Di[Dp[i]:Dp[i + 1]].tolist(), Dv[Dp[i]:Dp[i + 1]].tolist()):
            for col, val in rows[j].items():
                acc[col] = acc.get(col, 0.0) + w * val
        rows[i] = acc
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices, data = [], []
    for i in range(n):
        items = sorted((c, v) for c, v in rows[i].items() if v != 0.0)
        indptr[i + 1] = indptr[i] + len(items)
        indices.extend(c for c, _ in items)
        data.extend(v for _, v in items)
    return sp.csr_matrix((np.asarray(data, dtype=float), np.asarray(indices, dtype=np.int64),
                          indptr), shape=(n, m))
