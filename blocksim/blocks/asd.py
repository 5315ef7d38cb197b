"""The paper's blocks: model-copy observer and additive state decomposition.

From Quan, Lin, Cai, "Output Feedback Tracking Control for a Class of
Uncertain Systems subject to Unmodeled Dynamics and Delay at Input"
(values fixed by ``docs/designs.md``): the :class:`Observer` of Theorem 2 and the
:class:`ASDSplit` of Theorem 3 (the additive state decomposition, eqs.
Dif_Pri_Sys / Dif_Sec_Sys). Both hold a *nominal* model, linear
``x' = A x + b u`` or nonlinear ``x' = f(t, x) + b u``, with ``y = c^T x``;
the linear forms are LTI and may be fused by the compiler.
"""

from __future__ import annotations

import numpy as np

from .base import REQUIRED, Param, register
from .checks import as_matrix, as_vector
from .expressions import (Definitions, SystemFunction, batch_constants, constants_match,
                          parse_constants)
from .linear import LinearBlock

__all__ = ["Observer", "ASDSplit"]

_MODEL_PARAMS = (
    Param("A", None, "nominal state matrix (n, n); give A or f", "matrix"),
    Param("f", None, "nominal drift f(t, x): expression(s) or callable; give A or f", "expr"),
    Param("b", REQUIRED, "input matrix (n,) or (n, m)", "matrix"),
)


def _column_matrix(block, name, value, n=None):
    """``(n, m)`` from a vector (a column, ``m = 1``) or a matrix."""
    if np.ndim(value) <= 1:
        arr = as_vector(name, value).reshape(-1, 1)
    else:
        arr = as_matrix(name, value)
    if n is not None and arr.shape[0] != n:
        raise block.param_error(name, f"expected {n} rows (one per state), got shape "
                                f"{arr.shape}")
    return arr


def _row_matrix(block, name, value, n):
    """``(p, n)`` from a vector (a row, ``p = 1``) or a matrix."""
    arr = as_matrix(name, value)
    if arr.shape[1] != n:
        raise block.param_error(name, f"expected {n} columns (one per state), got shape "
                                f"{arr.shape}")
    return arr


class _NominalModelBlock(LinearBlock):
    """Reads the nominal model ``A``/``f``, ``b``, ``c``, ``x0``, ``constants``."""

    #: (the nonlinear form batched where f is columnwise; the initial state is the batch's)
    batch_varying = ("x0", "constants")

    @classmethod
    def expression_variables(cls, params):
        """Names the drift ``f`` binds itself (``t``, ``x``, ``let``)."""
        return {"t", "x", *(params.get("let") or {})}

    def _read_model(self, c_required):
        P = self.params
        if (P["A"] is None) == (P["f"] is None):
            raise self.param_error("A", "give exactly one of A (linear model) and f "
                                   "(nonlinear model)")
        consts = parse_constants("constants", P["constants"], ("t", "x"))
        if P["A"] is not None:
            A = as_matrix("A", P["A"])
            n = A.shape[0]
            if A.shape != (n, n):
                raise self.param_error("A", f"must be square, got shape {A.shape}")
            B = _column_matrix(self, "b", P["b"], n)
        else:
            A = None
            B = _column_matrix(self, "b", P["b"])
            n = B.shape[0]
        x0 = as_vector("x0", P["x0"])
        if x0.size == 1 and n != 1:
            x0 = np.full(n, x0[0])
        if x0.size != n:
            raise self.param_error("x0", f"expected {n} elements, got {x0.size}")
        if P["c"] is None:
            if c_required:
                raise self.param_error("c", "needs the output vector c (n,)")
            C = None
        else:
            C = _row_matrix(self, "c", P["c"], n)
        fn = None
        if A is None:
            defs = Definitions("let", P["let"], ("t", "x"), consts)
            fn = SystemFunction("f", P["f"], ("t", "x"), consts, defs)
            if fn.exprs is not None:
                fx = fn.probe(0.0, x0.copy())
                if fx.size not in (1, n):
                    raise self.param_error("f", f"gives {fx.size} values for {n} states")
        self.n, self.m = n, B.shape[1]
        self.p = 0 if C is None else C.shape[0]
        self.A, self.B, self.C, self.fn = A, B, C, fn
        return x0

    def _nonlinear_states(self, x0):
        self._model = None
        self.n_states = self.n
        self.x0 = x0
        # A batch of runs at once (x of shape (M, n)) when f is columnwise.
        self.batched = self.fn.columnwise

    def kernel(self, k):
        if self._model is not None:
            return False          # (the linear form is fused)
        if k.what == "derivative":
            self._drift_kernel(k, next(iter(self.inputs)))    # u (Observer), u_p (ASDSplit)
            return True
        if k.what != "output":
            return False
        self._output_kernel(k)
        return True

    def _output_kernel(self, k):
        """Kernel lines of the outputs (the nonlinear form)."""
        raise NotImplementedError

    def _drift_kernel(self, k, u_port):
        """Kernel lines of ``dx = f(t, x) + B u`` (the nonlinear form)."""
        from .kernel_expr import linear_terms, system_function

        n = self.n
        xs = [k.x(i) for i in range(n)]
        f = system_function(k, self.fn, n, {"t": k.t, "x": xs})
        us = [k.u(u_port, j) for j in range(self.m)]
        bu = linear_terms(k, self.B, us)
        for i in range(n):
            k.line(f"{k.dx(i)} = ({f[i]}) + {bu[i]}")

    def batch_compatible(self, runs):
        return constants_match([r.fn for r in runs])

    def start_batch(self, t0, runs):
        # (the work of a batch: the runs' constants, a column each, or None if equal)
        return batch_constants([r.fn for r in runs])

    def _drift(self, t, x, u, dx, work):
        """``dx = f(t, x) + B u`` (nonlinear form; in a batch ``x``, ``u`` and ``dx`` have a
        row per run, and ``work`` holds the runs' constants)."""
        if x.ndim == 2:
            self.fn.evaluate_batch(dx, t, x, constants=work)
            dx += u @ self.B.T
        elif self.B.size == 1:
            self.fn.evaluate_into(dx, t, x)
            dx[0] += self.B[0, 0] * u[0]
        else:
            self.fn.evaluate_into(dx, t, x)
            dx += self.B @ u


@register
class Observer(_NominalModelBlock):
    """Model-copy observer of the lumped disturbance (Theorem 2 of the paper).

    ``xhat' = f(t, xhat) + b u`` (or ``A xhat + b u``), ``xhat(t0) = x0``,
    ``dhat = y - c^T xhat``.

    Ports
    -----
    u : width ``m`` (columns of ``b``; 1 for a vector ``b``): the applied input.
    y : width ``p`` (1 for a vector ``c``): the measured output.
    xhat : width ``n``: the state of the transformed, uncertainty-free model.
    dhat : width ``p``: the lumped disturbance at the output.

    Parameters
    ----------
    A : array_like, shape (n, n), optional
        Nominal state matrix (linear model). Give ``A`` or ``f``.
    f : str, list of str, or callable, optional
        Nominal drift ``f(t, x)`` (nonlinear model): a safe expression of
        ``t`` (s), ``x`` (array, ``x[0]``) and the ``constants``, one
        expression per state, or a callable ``f(t, x)``.
    b : array_like, shape (n,) or (n, m)
        Input matrix (required).
    c : array_like, shape (n,) or (p, n)
        Output map ``y = c^T x`` (required).
    x0 : float or array_like, default 0
        Initial estimate ``xhat(t0)``; the paper's is 0.
    constants : dict, default {}
        Named values for ``f`` (e.g. the nominal parameters ``theta_hat``).
    let : dict, default {}
        Local definitions of ``f`` (name -> expression of ``t``, ``x``, the
        constants and the definitions above), evaluated in order.

    States
    ------
    ``n`` states: ``xhat``.

    Feedthrough
    -----------
    ``y -> dhat`` only; ``u`` reaches the outputs only through the state.

    Notes
    -----
    There is deliberately no output injection (no ``L (y - c^T xhat)`` term).
    The paper (Theorem 1) writes the uncertain plant as the nominal model
    driven by the same input plus a disturbance lumped at the output,
    ``x_new' = f(t, x_new) + b u``, ``x_new(0) = 0``,
    ``y = c^T x_new + d_new``. A copy of that model started from the same
    initial state reproduces ``x_new`` identically, so ``dhat = y - c^T xhat``
    *is* ``d_new`` at every instant (Theorem 2, Remark 4): the lumped
    disturbance is observed directly, not asymptotically. Output injection
    would feed ``d_new`` back into ``xhat``, which would then no longer equal
    ``x_new``, and ``dhat`` would become a filtered, lagging estimate.
    The price is that the nominal model must be stable (Assumption 1 of the
    paper): an unstable ``f`` makes ``xhat`` diverge.

    The linear form (``A`` given) is LTI and may be fused with its linear
    neighbours; the nonlinear form is evaluated by the block.
    """

    parameters = _MODEL_PARAMS + (
        Param("c", REQUIRED, "output vector (n,) or matrix (p, n)", "matrix"),
        Param("x0", 0.0, "initial estimate xhat(t0) (n,)", "vector"),
        Param("constants", None, "named constants of f", "constants"),
        Param("let", None, "local definitions of f {name: expression}, evaluated in order",
              "definitions"),
    )

    def setup(self):
        x0 = self._read_model(c_required=True)
        n, m, p = self.n, self.m, self.p
        self.declare_ports(inputs={"u": m, "y": p}, outputs={"xhat": n, "dhat": p})
        self.set_feedthrough([("y", "dhat")])
        if self.A is None:
            self._nonlinear_states(x0)
            return
        Bf = np.hstack([self.B, np.zeros((n, p))])
        Cf = np.vstack([np.eye(n), -self.C])
        Df = np.zeros((n + p, m + p))
        Df[n:, m:] = np.eye(p)
        self.set_model(self.A, Bf, Cf, Df, x0)

    def output(self, t, x, u, y, work):
        if self._model is not None:
            return super().output(t, x, u, y, work)
        y[0][:] = x
        y[1][:] = u[1] - (x @ self.C.T if x.ndim == 2 else self.C @ x)

    def derivative(self, t, x, u, dx, work):
        if self._model is not None:
            return super().derivative(t, x, u, dx, work)
        self._drift(t, x, u[0], dx, work)

    def _output_kernel(self, k):
        from .kernel_expr import linear_terms

        xs = [k.x(i) for i in range(self.n)]
        for i in range(self.n):
            k.line(f"{k.y('xhat', i)} = {xs[i]}")
        for j, cx in enumerate(linear_terms(k, self.C, xs)):
            k.line(f"{k.y('dhat', j)} = {k.u('y', j)} - {cx}")


@register
class ASDSplit(_NominalModelBlock):
    """Additive state decomposition ``x = x_p + x_s`` (Theorem 3 of the paper).

    The primary system ``x_p' = f(t, x_p) + b u_p`` (or ``A x_p + b u_p``),
    ``x_p(t0) = x0``, is integrated inside the block; the secondary state is
    what remains of the total state: ``x_s = x - x_p``.

    Ports
    -----
    u_p : width ``m`` (columns of ``b``): the primary input.
    x : width ``n``: the total state (e.g. an :class:`Observer`'s ``xhat``).
    x_p : width ``n``: the primary state.
    x_s : width ``n``: the secondary state ``x - x_p``.
    y_p : width ``p``, only when ``c`` is given: ``c^T x_p``.
    y_s : width ``p``, only when ``c`` is given: ``c^T x_s``.

    Parameters
    ----------
    A : array_like, shape (n, n), optional
        Primary state matrix (linear model). Give ``A`` or ``f``.
    f : str, list of str, or callable, optional
        Primary drift ``f(t, x)``, as for :class:`Observer` (the expressions
        call the primary state ``x``).
    b : array_like, shape (n,) or (n, m)
        Input matrix of the primary system (required).
    c : array_like, shape (n,) or (p, n), optional
        Output map; adds the ports ``y_p`` and ``y_s``.
    x0 : float or array_like, default 0
        Primary initial state ``x_p(t0)`` (the paper's is 0).
    constants : dict, default {}
        Named values for ``f``.
    let : dict, default {}
        Local definitions of ``f``, evaluated in order (as for ``Observer``).

    States
    ------
    ``n`` states: ``x_p``.

    Feedthrough
    -----------
    ``x -> x_s`` and ``x -> y_s`` only.

    Notes
    -----
    For an original system ``x' = F(t, x, u)``, the primary system above and
    the derived secondary system ``x_s' = F(t, x_p + x_s, u) - f(t, x_p) -
    b u_p``, ``x_s(t0) = x(t0) - x_p(t0)`` (eq. Dif_Sec_Sys) satisfy
    ``x = x_p + x_s`` at all times, whatever ``u_p``: the block computes
    ``x_s`` from that identity instead of integrating the secondary system.
    In the paper the total state is the observer's ``xhat_new``, the primary
    model is the nominal one, and ``u_p`` is the tracking controller, so
    ``x_p`` carries the tracking task and ``x_s`` the input realization.
    The linear form is LTI and may be fused.
    """

    parameters = _MODEL_PARAMS + (
        Param("c", None, "output vector (n,) or matrix (p, n); adds y_p, y_s", "matrix"),
        Param("x0", 0.0, "primary initial state x_p(t0) (n,)", "vector"),
        Param("constants", None, "named constants of f", "constants"),
        Param("let", None, "local definitions of f {name: expression}, evaluated in order",
              "definitions"),
    )

    def setup(self):
        x0 = self._read_model(c_required=False)
        n, m, p = self.n, self.m, self.p
        outs = {"x_p": n, "x_s": n}
        ft = [("x", "x_s")]
        if p:
            outs.update(y_p=p, y_s=p)
            ft.append(("x", "y_s"))
        self.declare_ports(inputs={"u_p": m, "x": n}, outputs=outs)
        self.set_feedthrough(ft)
        if self.A is None:
            self._nonlinear_states(x0)
            return
        eye = np.eye(n)
        Bf = np.hstack([self.B, np.zeros((n, n))])
        Cf = [eye, -eye]
        Df = [np.zeros((n, m + n)), np.hstack([np.zeros((n, m)), eye])]
        if p:
            Cf += [self.C, -self.C]
            Df += [np.zeros((p, m + n)), np.hstack([np.zeros((p, m)), self.C])]
        self.set_model(self.A, Bf, np.vstack(Cf), np.vstack(Df), x0)

    def output(self, t, x, u, y, work):
        if self._model is not None:
            return super().output(t, x, u, y, work)
        y[0][:] = x
        np.subtract(u[1], x, out=y[1])
        if self.p:
            if x.ndim == 2:      # (a batch: a row per run)
                y[2][:] = x @ self.C.T
                y[3][:] = y[1] @ self.C.T
            else:
                y[2][:] = self.C @ x
                y[3][:] = self.C @ y[1]

    def derivative(self, t, x, u, dx, work):
        if self._model is not None:
            return super().derivative(t, x, u, dx, work)
        self._drift(t, x, u[0], dx, work)

    def _output_kernel(self, k):
        from .kernel_expr import linear_terms

        names = list(self.outputs)
        n = self.n
        xs = [k.x(i) for i in range(n)]
        xsec = []
        for i in range(n):
            k.line(f"{k.y(names[0], i)} = {xs[i]}")
            k.line(f"{k.y(names[1], i)} = {k.u('x', i)} - {xs[i]}")
            xsec.append(k.y(names[1], i))
        if self.p:
            for j, src in enumerate(linear_terms(k, self.C, xs)):
                k.line(f"{k.y(names[2], j)} = {src}")
            for j, src in enumerate(linear_terms(k, self.C, xsec)):
                k.line(f"{k.y(names[3], j)} = {src}")
