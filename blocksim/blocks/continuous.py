"""Continuous-time linear blocks."""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import REQUIRED, Param, register
from .checks import as_matrix, as_vector
from .linear import LinearBlock, tf_to_ss

__all__ = ["TransferFunction", "StateSpace", "Integrator"]


@register
class TransferFunction(LinearBlock):
    """SISO transfer function ``num(s)/den(s)``.

    Ports
    -----
    in : width 1.
    out : width 1.

    Parameters
    ----------
    num : array_like
        Numerator coefficients, descending powers of ``s``.
    den : array_like
        Denominator coefficients, descending powers; ``den[0] != 0``,
        ``len(num) <= len(den)`` after leading zeros of ``num`` are dropped.

    States
    ------
    ``len(den) - 1`` states of the controllable canonical form, zero initial
    state.

    Feedthrough
    -----------
    ``in -> out`` only when biproper (``len(num) == len(den)``).
    """

    parameters = (
        Param("num", REQUIRED, "numerator, descending powers of s", "vector"),
        Param("den", REQUIRED, "denominator, descending powers of s", "vector"),
    )

    def setup(self):
        num = as_vector("num", self.params["num"])
        den = as_vector("den", self.params["den"])
        if den[0] == 0:
            raise self.param_error("den", f"leading coefficient must be non-zero, got {den.tolist()}")
        nz = np.flatnonzero(num)
        num = num[nz[0]:] if nz.size else np.zeros(1)
        if num.size > den.size:
            raise self.param_error(
                "num", f"improper transfer function: numerator degree {num.size - 1} > "
                f"denominator degree {den.size - 1}")
        self.num, self.den = num, den
        self.declare_ports(inputs={"in": 1}, outputs={"out": 1})
        self.set_model(*tf_to_ss(num, den))


@register
class StateSpace(LinearBlock):
    """Linear state-space system ``x' = A x + B u``, ``y = C x + D u``.

    Ports
    -----
    in : width ``B.shape[1]``.
    out : width ``C.shape[0]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    D : array_like, shape (p, m), default zeros
    x0 : array_like, shape (n,), default zeros

    Feedthrough
    -----------
    ``in -> out`` when ``D`` has a non-zero entry.
    """

    parameters = (
        Param("A", REQUIRED, "state matrix (n, n)", "matrix"),
        Param("B", REQUIRED, "input matrix (n, m)", "matrix"),
        Param("C", REQUIRED, "output matrix (p, n)", "matrix"),
        Param("D", 0.0, "feedthrough matrix (p, m)", "matrix"),
        Param("x0", 0.0, "initial state (n,)", "vector"),
    )

    def setup(self):
        A = as_matrix("A", self.params["A"])
        n = A.shape[0]
        if A.shape != (n, n):
            raise self.param_error("A", f"must be square, got shape {A.shape}")
        B = as_matrix("B", self.params["B"], shape=(n, None))
        m = B.shape[1]
        C = as_matrix("C", self.params["C"], shape=(None, n))
        p = C.shape[0]
        Dv = np.asarray(self.params["D"], dtype=float)
        D = np.zeros((p, m)) if Dv.ndim == 0 and Dv == 0 else as_matrix("D", Dv, shape=(p, m))
        x0 = as_vector("x0", self.params["x0"])
        if x0.size == 1 and n != 1:
            x0 = np.full(n, x0[0])
        if x0.size != n:
            raise self.param_error("x0", f"expected {n} elements, got {x0.size}")
        self.declare_ports(inputs={"in": m}, outputs={"out": p})
        self.set_model(A, B, C, D, x0)


@register
class Integrator(LinearBlock):
    """Integrator ``y = x``, ``x' = u``.

    Ports
    -----
    in : any width ``w``.
    out : width ``w``.

    Parameters
    ----------
    x0 : float or array_like
        Initial state; a scalar is broadcast to the width.

    Feedthrough
    -----------
    None (the output is the state).
    """

    parameters = (Param("x0", 0.0, "initial state", "vector"),)

    def setup(self):
        self.x0_param = as_vector("x0", self.params["x0"])
        w = self.x0_param.size if self.x0_param.size > 1 else None
        self.declare_ports(inputs={"in": w}, outputs={"out": w})

    def output_widths(self, in_widths):
        return {"out": self.declared_outputs["out"] or in_widths.get("in")}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        x0 = self.x0_param if self.x0_param.size == w else np.full(w, self.x0_param[0])
        if x0.size != w:
            raise DiagramError(f"x0 has {self.x0_param.size} elements, input width is {w}",
                               port="in")
        eye = np.eye(w)
        self.set_model(np.zeros((w, w)), eye, eye, np.zeros((w, w)), x0)
