"""Parameter conversion helpers shared by block classes.

Each helper turns a user value into the numpy form a block needs and raises
:class:`~blocksim.errors.ParameterError` naming the parameter when it cannot.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = ["as_float", "as_vector", "as_matrix", "as_positive", "as_int", "as_port_count",
           "as_proper_tf", "as_state_space", "show_value", "broadcast_params", "MAX_PORTS"]


def _array(name, value):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"expected a number or an array of numbers, got {value!r}",
                             param=name) from None
    return arr


def as_float(name, value, *, finite=True):
    """A Python float from a scalar (or a one-element array)."""
    arr = _array(name, value)
    if arr.size != 1:
        raise ParameterError(f"expected a scalar, got shape {arr.shape}", param=name)
    v = float(arr.reshape(()))
    if finite and not np.isfinite(v):
        raise ParameterError(f"must be finite, got {v}", param=name)
    return v


def as_positive(name, value, *, allow_zero=False):
    """A float > 0 (or >= 0 with ``allow_zero``)."""
    v = as_float(name, value)
    if v < 0 or (v == 0 and not allow_zero):
        raise ParameterError(f"must be {'>= 0' if allow_zero else '> 0'}, got {v}", param=name)
    return v


def as_int(name, value, *, minimum=None, maximum=None):
    """An int (a float with an integral value is accepted)."""
    v = as_float(name, value)
    if v != int(v):
        raise ParameterError(f"expected an integer, got {v}", param=name)
    v = int(v)
    if minimum is not None and v < minimum:
        raise ParameterError(f"must be >= {minimum}, got {v}", param=name)
    if maximum is not None and v > maximum:
        raise ParameterError(f"must be <= {maximum}, got {v}", param=name)
    return v


MAX_PORTS = 10_000
"""Most ports a block may declare through a count parameter."""


def as_port_count(name, value):
    """A number of ports: an int in ``[1, max_ports]`` (:mod:`blocksim.limits`)."""
    from .. import limits
    return as_int(name, value, minimum=1, maximum=limits.current().max_ports)


def as_vector(name, value, *, size=None, finite=True):
    """A 1-D float array; scalars become length 1."""
    arr = np.atleast_1d(_array(name, value))
    if arr.ndim != 1:
        raise ParameterError(f"expected a vector, got shape {arr.shape}", param=name)
    if size is not None and arr.size != size:
        raise ParameterError(f"expected {size} elements, got {arr.size}", param=name)
    if finite and not np.all(np.isfinite(arr)):
        raise ParameterError("must be finite", param=name)
    return arr.copy()


def as_matrix(name, value, *, shape=None, finite=True):
    """A 2-D float array; a scalar is 1x1, a vector a row unless ``shape`` says."""
    arr = _array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        if shape is not None and shape[1] == 1 and arr.size == shape[0]:
            arr = arr.reshape(-1, 1)
        else:
            arr = arr.reshape(1, -1)
    if arr.ndim != 2:
        raise ParameterError(f"expected a matrix, got shape {arr.shape}", param=name)
    if shape is not None:
        want = tuple(s if s is not None else arr.shape[k] for k, s in enumerate(shape))
        if arr.shape != want:
            raise ParameterError(f"expected shape {want}, got {arr.shape}", param=name)
    if finite and not np.all(np.isfinite(arr)):
        raise ParameterError("must be finite", param=name)
    return arr.copy()


def as_proper_tf(num, den):
    """Numerator and denominator of a proper SISO transfer function.

    Leading zeros of the numerator are dropped; errors name ``num`` or
    ``den`` (a zero leading denominator coefficient, an improper function).

    Returns
    -------
    num, den : ndarray, 1-D
    """
    num = as_vector("num", num)
    den = as_vector("den", den)
    for name, v in (("num", num), ("den", den)):
        if v.size == 0:
            raise ParameterError("needs at least one coefficient", param=name)
    if den[0] == 0:
        raise ParameterError(f"leading coefficient must be non-zero, got {den.tolist()}",
                             param="den")
    nz = np.flatnonzero(num)
    num = num[nz[0]:] if nz.size else np.zeros(1)
    if num.size > den.size:
        raise ParameterError(f"improper transfer function: numerator degree {num.size - 1} > "
                             f"denominator degree {den.size - 1} (the output would depend "
                             f"on future inputs)", param="num")
    return num, den


def as_state_space(A, B, C, D=0.0, x0=0.0):
    """Matrices and initial state of a state-space system ``(A, B, C, D)``.

    The one check of :class:`~blocksim.blocks.continuous.StateSpace` and
    :class:`~blocksim.blocks.discrete.DiscreteStateSpace`; errors name the
    parameter (``A``, ``B``, ``C``, ``D`` or ``x0``).

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix; must be square.
    B : array_like, shape (n, m)
        Input matrix (a flat list is one row, so it fits only ``n == 1``).
    C : array_like, shape (p, n)
        Output matrix; a flat list is one row.
    D : array_like, shape (p, m), optional
        Feedthrough matrix. A single zero (``0``, ``[0]`` or ``[[0]]``, the
        default) means ``zeros((p, m))`` whatever ``p`` and ``m``; any other
        value must have shape ``(p, m)`` (a flat list of ``p`` values is a
        column when ``m == 1``).
    x0 : array_like, shape (n,), optional
        Initial state; a scalar is broadcast to every state. Default zeros.

    Returns
    -------
    A, B, C, D : ndarray
        Float arrays of shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.
    x0 : ndarray, shape (n,)

    Raises
    ------
    ParameterError
        A value is not numeric, not finite, or of the wrong shape.
    """
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ParameterError(f"must be square, got shape {A.shape}", param="A")
    B = as_matrix("B", B, shape=(n, None))
    m = B.shape[1]
    C = as_matrix("C", C, shape=(None, n))
    p = C.shape[0]
    Dv = _array("D", D)
    if Dv.size == 1 and float(Dv.reshape(())) == 0.0:
        D = np.zeros((p, m))
    else:
        D = as_matrix("D", D, shape=(p, m))
    x0 = as_vector("x0", x0)
    if x0.size == 1 and n != 1:
        x0 = np.full(n, x0[0])
    if x0.size != n:
        raise ParameterError(f"expected {n} elements, got {x0.size}", param="x0")
    return A, B, C, D, x0


def show_value(a):
    """A short text of a number or array for messages."""
    a = np.asarray(a)
    return repr(float(a.reshape(()))) if a.size == 1 else str(a.tolist())


def broadcast_params(block, names, values):
    """Broadcast parameter vectors to one width; the error names the first."""
    try:
        return [v.copy() for v in np.broadcast_arrays(*values)]
    except ValueError:
        raise block.param_error(names[0], ", ".join(names) + " must have equal widths "
                                f"or be scalars, got {[v.size for v in values]}") from None
