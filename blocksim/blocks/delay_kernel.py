"""The compiled form of :class:`~blocksim.blocks.delay.Delay`: plain functions over arrays.

The numba back end jits these (the python back end calls the block's own
methods, which are faster in plain Python). They compute what
:meth:`Delay.output` and :meth:`Delay.on_step` compute, on the arrays of the
block's history packed by :meth:`Delay.kernel_pack`:

``T`` (capacity,)
    Accepted times; ``T[:n]`` are used.
``V`` (capacity, width)
    The input at those times.
``meta`` int64 (4,)
    ``[n, extrapolations, k, nj]``: points stored, extrapolations, the
    interval of the last lookup (where the next one starts looking) and the
    number of jumps.
``J``, ``JT``
    Indices and times of the jumps of the input (two points at one time),
    ``[:nj]`` used, with room for more.
"""

from __future__ import annotations

__all__ = ["delay_value", "delay_push"]


def delay_value(T, V, meta, J, JT, t, tau, order, i):
    """Element ``i`` of the delay's output at ``t >= t0 + tau`` (see ``Delay.output``)."""
    n = meta[0]
    q = t - tau
    nj = meta[3]
    if nj:
        lo, hi = 0, nj           # bisect_right(JT, q)
        while lo < hi:
            mid = (lo + hi) // 2
            if q < JT[mid]:
                hi = mid
            else:
                lo = mid + 1
        c0 = lo
        snap = 1e-12 * max(1.0, abs(q))
        for c in (c0 - 1, c0):
            if 0 <= c < nj and abs(JT[c] - q) <= snap:
                j = J[c]
                return V[j, i] if t >= JT[c] + tau else V[j - 1, i]
    last = n - 1
    t_last = T[last]
    if q >= t_last:
        if n == 1 or q - t_last <= 1e-9 * (t_last - T[last - 1]):
            return V[last, i]
        meta[1] += 1        # extrapolated: only a fixed step dt > tau gets here
        if t_last <= T[last - 1]:       # the newest point is a jump: held
            return V[last, i]
        a = (q - T[last - 1]) / (t_last - T[last - 1])
        return V[last, i] * a + (1.0 - a) * V[last - 1, i]
    if q <= T[0]:
        return V[0, i]
    # k with T[k] <= q < T[k+1]: a walk from the last interval, else bisection
    k = min(max(meta[2], 0), last - 1)
    steps = 0
    while T[k] > q and steps <= 8:
        k -= 1
        steps += 1
    while T[k + 1] <= q and steps <= 8:
        k += 1
        steps += 1
    if steps > 8:
        lo, hi = 0, n            # bisect_right(T[:n], q) - 1
        while lo < hi:
            mid = (lo + hi) // 2
            if q < T[mid]:
                hi = mid
            else:
                lo = mid + 1
        k = lo - 1
    meta[2] = k
    tk = T[k]
    h = T[k + 1] - tk
    s = q - tk
    if s <= 1e-9 * h:
        return V[k, i]
    if h - s <= 1e-9 * h:
        return V[k + 1, i]
    lo, hi = 0, n
    for c in range(nj):
        if J[c] <= k:
            lo = J[c]
        else:
            hi = J[c]
            break
    m = min(order + 1, hi - lo)
    if m == 1:
        return V[k, i]
    j0 = min(max(k - order // 2, lo), hi - m)
    if m == 2:
        a = s / h
        return V[k + 1, i] * a + (1.0 - a) * V[k, i]
    if m == 4:
        a, b, c, e = T[j0], T[j0 + 1], T[j0 + 2], T[j0 + 3]
        qa, qb, qc, qe = q - a, q - b, q - c, q - e
        w0 = qb * qc * qe / ((a - b) * (a - c) * (a - e))
        w1 = qa * qc * qe / ((b - a) * (b - c) * (b - e))
        w2 = qa * qb * qe / ((c - a) * (c - b) * (c - e))
        w3 = qa * qb * qc / ((e - a) * (e - b) * (e - c))
        return w0 * V[j0, i] + w1 * V[j0 + 1, i] + w2 * V[j0 + 2, i] + w3 * V[j0 + 3, i]
    # barycentric formula of the second kind over T[j0:j0+m]
    num = 0.0
    den = 0.0
    for r in range(m):
        bw = 1.0
        for c in range(m):
            if c != r:
                bw *= T[j0 + r] - T[j0 + c]
        wr = (1.0 / bw) / (q - T[j0 + r])
        num += wr * V[j0 + r, i]
        den += wr
    return num / den


def delay_push(T, V, meta, J, JT, t, i, value):
    """Element ``i`` of the input at an accepted ``t``; element ``width - 1`` commits.

    As ``Delay.on_step``: at the time of the newest point again (a breakpoint
    shows the left limit, then the value) a different value is a jump, kept
    as a second point at that time; a second different value replaces it.
    """
    n = meta[0]
    w = V.shape[1]
    V[n, i] = value
    if i < w - 1:
        return 0
    if n and t <= T[n - 1]:
        close = True
        for c in range(w):
            a = V[n - 1, c]
            b = V[n, c]
            if not (a == b or abs(a - b) <= 1e-300 + 1e-10 * abs(b)):
                close = False
        if close:
            return 0
        nj = meta[3]
        if nj and J[nj - 1] == n - 1:
            for c in range(w):
                V[n - 1, c] = V[n, c]
            return 0
        J[nj] = n
        JT[nj] = T[n - 1]
        meta[3] = nj + 1
        T[n] = T[n - 1]
    else:
        T[n] = t
    meta[0] = n + 1
    return 0
