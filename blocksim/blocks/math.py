"""Math blocks: gains, sums and signal routing."""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import Param, register
from .checks import as_matrix
from .linear import LinearBlock

__all__ = ["Gain", "Sum"]


@register
class Gain(LinearBlock):
    """Gain ``y = K u``: elementwise for a scalar ``K``, matrix product else.

    Ports
    -----
    in : any width (scalar ``K``) or ``K.shape[1]``.
    out : the input width (scalar ``K``) or ``K.shape[0]``.

    Parameters
    ----------
    K : float or array_like, shape (p, m)
        Gain; a vector is a row ``(1, m)``.

    Feedthrough
    -----------
    ``in -> out`` unless ``K`` is all zeros.
    """

    parameters = (Param("K", 1.0, "scalar or (p, m) matrix gain", "matrix"),)

    def setup(self):
        K = np.asarray(self.params["K"], dtype=float)
        if K.ndim == 0:
            self.K = None
            self.k = float(K)
            self.declare_ports(inputs={"in": None}, outputs={"out": None})
        else:
            self.K = as_matrix("K", K)
            self.declare_ports(inputs={"in": self.K.shape[1]}, outputs={"out": self.K.shape[0]})

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        K = self.k * np.eye(w) if self.K is None else self.K
        self.set_model(np.zeros((0, 0)), np.zeros((0, w)), np.zeros((K.shape[0], 0)), K)


def _parse_signs(name, value, error):
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if value < 1:
            raise error(name, f"needs at least one input, got {value}")
        return [1.0] * int(value)
    if isinstance(value, str):
        text = value.replace("|", "")
        if not text or any(c not in "+-" for c in text):
            raise error(name, f"expected a string of '+' and '-' such as '+-', got {value!r}")
        return [1.0 if c == "+" else -1.0 for c in text]
    try:
        signs = [float(v) for v in value]
    except TypeError:
        raise error(name, f"expected '+-' signs, a count or a list of numbers, got {value!r}")
    if not signs:
        raise error(name, "needs at least one input")
    return signs


@register
class Sum(LinearBlock):
    """Weighted sum ``y = sum_i s_i u_i`` of the inputs ``in1 ... inN``.

    Ports
    -----
    in1 ... inN : equal widths ``w``; a width-1 input is broadcast.
    out : width ``w``.

    Parameters
    ----------
    signs : str, int or list of float
        ``"+-+"`` (one character per input, ``|`` ignored), a number of
        inputs all added, or explicit weights.

    Feedthrough
    -----------
    Every input to ``out``.
    """

    parameters = (Param("signs", "++", "signs such as '+-', or weights", "any"),)

    def setup(self):
        self.signs = _parse_signs("signs", self.params["signs"], self.param_error)
        self.declare_ports(inputs=[f"in{k + 1}" for k in range(len(self.signs))],
                           outputs={"out": None})

    def output_widths(self, in_widths):
        # Widest known input; in a loop the other inputs follow the output.
        known = [w for w in in_widths.values() if w is not None]
        return {"out": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        blocks = []
        for (port, width), sign in zip(in_widths.items(), self.signs):
            if width == w:
                blocks.append(sign * np.eye(w))
            elif width == 1:
                blocks.append(sign * np.ones((w, 1)))
            else:
                raise DiagramError(f"width {width} does not match the sum's width {w}", port=port)
        D = np.hstack(blocks)
        self.set_model(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((w, 0)), D)
