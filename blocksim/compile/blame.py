"""Which block a non-finite value comes from, the same on every path.

When a NaN or an infinity is found in the signal buffer, many ports hold one
at once: the block that produced it and everything downstream. The fused path
computes a whole batch of linear blocks in one product and the unfused path
block by block, and the states of a failed trial step may already be
non-finite, so "the first non-finite port in evaluation order" names
different blocks on the two paths. :func:`origin` names the same one: a port
holding a non-finite value whose block's inputs are all finite (the value
was made there, from finite inputs or from the block's own state), the first
such in evaluation order; only when every non-finite port is fed by another
(a loop) is the first in evaluation order named.
"""

from __future__ import annotations

import numpy as np

from ..model import PortRef

__all__ = ["origin"]


def origin(plan, signals, states):
    """The output port a non-finite value originates at, or ``None``.

    Parameters
    ----------
    plan : blocksim.compile.plan.Plan
        The compiled diagram.
    signals : ndarray
        The signal part of the run-time buffer (``plan.signal_slices``).
    states : ndarray
        The state vector (``plan.state_slices``).

    Returns
    -------
    PortRef or None
        ``None`` when every signal is finite.
    """
    slices = plan.signal_slices
    bad = [ref for st in plan.stages for ref in st.ports
           if not np.isfinite(signals[slices[ref]]).all()]
    if not bad:
        return None
    bad_set = set(bad)
    blocks = plan.diagram.blocks
    drivers = plan.drivers
    fed_finite, from_state = [], []
    for ref in bad:
        srcs = [drivers.get(PortRef(ref.block, p)) for p in blocks[ref.block].inputs]
        if any(s in bad_set for s in srcs if s is not None):
            continue
        sl = plan.state_slices.get(ref.block)
        if sl is not None and not np.isfinite(states[sl]).all():
            from_state.append(ref)   # its own state diverged
        else:
            fed_finite.append(ref)   # made non-finite here from finite inputs
    for group in (fed_finite, from_state):
        if group:
            return group[0]
    return bad[0]
