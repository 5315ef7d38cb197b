"""A continuous-time linear state-space model with named states, inputs and outputs.

:func:`blocksim.linearize` returns a :class:`LinearSystem`; it needs only
numpy and scipy. :meth:`LinearSystem.to_control` hands it to python-control
(the optional extra ``blocksim[control]``) for anything beyond poles, zeros,
gains and frequency responses.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LinearSystem", "CONTROL_HINT", "require_control", "grid_margins", "GM_INFINITE"]

CONTROL_HINT = 'python-control is not installed: pip install "blocksim[control]"'
"""The message of every feature that needs python-control when it is absent."""


def require_control():
    """The ``control`` module, or an :class:`ImportError` naming the extra to install."""
    try:
        import control
    except ImportError:
        raise ImportError(CONTROL_HINT) from None
    return control


class LinearSystem:
    """``x' = A x + B u``, ``y = C x + D u`` with names, at an operating point.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    D : array_like, shape (p, m)
    state_names, input_names, output_names : sequence of str, optional
        One name per state, input and output (default ``x[i]``, ``u[i]``,
        ``y[i]``).
    operating_point : dict, optional
        ``t`` (s), ``x`` (n,), ``u`` (m,), ``y`` (p,): where the model was
        taken (the values of the nonlinear diagram there).

    Attributes
    ----------
    A, B, C, D : ndarray
        Float arrays of the shapes above (``n``, ``m`` or ``p`` may be 0).
    state_names, input_names, output_names : list of str
    operating_point : dict

    Notes
    -----
    Time is in seconds, frequencies in rad/s. The model describes
    deviations from the operating point: ``x`` stands for
    ``x_total - x_op`` and so on.
    """

    def __init__(self, A, B, C, D, state_names=None, input_names=None, output_names=None,
                 operating_point=None):
        B = np.asarray(B, dtype=float)
        C = np.asarray(C, dtype=float)
        n = B.shape[0] if B.ndim == 2 else np.asarray(A).shape[0]
        self.A = np.asarray(A, dtype=float).reshape(n, n)
        m = B.shape[1] if B.ndim == 2 else np.asarray(D).shape[-1]
        p = C.shape[0] if C.ndim == 2 else np.asarray(D).shape[0]
        self.B = B.reshape(n, m)
        self.C = C.reshape(p, n)
        self.D = np.asarray(D, dtype=float).reshape(p, m)
        self.state_names = _names(state_names, n, "x")
        self.input_names = _names(input_names, m, "u")
        self.output_names = _names(output_names, p, "y")
        self.operating_point = dict(operating_point or {})

    # -- sizes ---------------------------------------------------------------
    @property
    def n_states(self):
        """Number of states ``n``."""
        return self.A.shape[0]

    @property
    def n_inputs(self):
        """Number of inputs ``m``."""
        return self.B.shape[1]

    @property
    def n_outputs(self):
        """Number of outputs ``p``."""
        return self.C.shape[0]

    def __repr__(self):
        return (f"<LinearSystem: {self.n_states} states, {self.n_inputs} inputs "
                f"({', '.join(self.input_names)}), {self.n_outputs} outputs "
                f"({', '.join(self.output_names)})>")

    # -- analysis ------------------------------------------------------------
    def poles(self):
        """Eigenvalues of ``A`` (rad/s), sorted by real part then imaginary part.

        Returns
        -------
        ndarray of complex, shape (n,)
        """
        if self.n_states == 0:
            return np.zeros(0, dtype=complex)
        ev = np.linalg.eigvals(self.A).astype(complex)
        return ev[np.lexsort((ev.imag, ev.real))]

    def zeros(self):
        """Invariant zeros (rad/s) of a square system.

        The finite generalized eigenvalues of the Rosenbrock pencil
        ``[[A, B], [C, D]] - s [[I, 0], [0, 0]]`` (:func:`scipy.linalg.eig`).
        They include the decoupling zeros: a pole cancelled by a zero appears
        in both :meth:`poles` and here, as with python-control.

        Returns
        -------
        ndarray of complex
            Sorted like :meth:`poles`.

        Raises
        ------
        ValueError
            The system is not square (``m != p``).
        """
        import scipy.linalg

        n, m, p = self.n_states, self.n_inputs, self.n_outputs
        if m != p:
            raise ValueError(f"zeros are computed for square systems; this one has {m} "
                             f"inputs and {p} outputs")
        if n == 0:
            return np.zeros(0, dtype=complex)
        M = np.block([[self.A, self.B], [self.C, self.D]])
        N = np.zeros_like(M)
        N[:n, :n] = np.eye(n)
        alpha, beta = scipy.linalg.eig(M, N, right=False, homogeneous_eigvals=True)
        scale = max(1.0, np.abs(M).max())
        finite = np.abs(beta) > 1e-10 * np.abs(alpha) / scale
        z = (alpha[finite] / beta[finite]).astype(complex)
        z = z[np.abs(z) < 1e12 * scale]
        return z[np.lexsort((z.imag, z.real))]

    def dc_gain(self):
        """Steady-state gain ``D - C A^-1 B``, shape (p, m).

        Where ``A`` is singular (an integrator) the gain is the limit
        ``G(j w)`` for ``w -> 0`` taken at ``w = 1e-12`` rad/s: entries
        with a pole at the origin come out huge (python-control returns
        ``inf``), finite ones stay accurate.
        """
        if self.n_states == 0:
            return self.D.copy()
        try:
            if np.linalg.cond(self.A) > 1e14:
                raise np.linalg.LinAlgError
            return self.D - self.C @ np.linalg.solve(self.A, self.B)
        except np.linalg.LinAlgError:
            g = self.frequency_response([1e-12])[:, :, 0]
            return np.where(np.abs(g) > 1e9, np.inf * np.sign(g.real), g.real)

    def frequency_response(self, w):
        """``G(j w) = C (j w I - A)^-1 B + D`` at the angular frequencies ``w``.

        Parameters
        ----------
        w : array_like, shape (k,)
            Frequencies in rad/s.

        Returns
        -------
        ndarray of complex, shape (p, m, k)
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))
        n = self.n_states
        out = np.empty((self.n_outputs, self.n_inputs, w.size), dtype=complex)
        eye = np.eye(n)
        for k, wk in enumerate(w):
            g = self.D.astype(complex)
            if n:
                g = g + self.C @ np.linalg.solve(1j * wk * eye - self.A, self.B)
            out[:, :, k] = g
        return out

    def margins(self, w=None):
        """Gain and phase margins of this system as a SISO loop transfer function.

        Parameters
        ----------
        w : array_like, optional
            Frequencies (rad/s) of the grid searched for crossovers when
            python-control is absent (default 4000 points from 1e-4 to 1e4).

        Returns
        -------
        (gm, pm, wg, wp)
            Gain margin ``gm`` (a ratio) at the phase crossover ``wg`` (rad/s),
            phase margin ``pm`` (degrees) at the gain crossover ``wp``;
            ``inf``/``nan`` where there is no crossover. python-control's
            ``stability_margins`` when it is installed, else the crossings of
            a dense logarithmic grid refined by root finding. A gain margin
            above :data:`GM_INFINITE` is rounding noise (-180 degrees reached
            by the round-off of a strictly proper response at a huge
            frequency) and reported as infinite.
        """
        if self.n_inputs != 1 or self.n_outputs != 1:
            raise ValueError(f"margins need a SISO system, got {self.n_outputs} outputs and "
                             f"{self.n_inputs} inputs")
        try:
            import control
        except ImportError:
            control = None
        if control is not None:
            gm, pm, _, wg, wp, _ = control.stability_margins(self.to_control())
            gm, pm, wg, wp = float(gm), float(pm), float(wg), float(wp)
        else:
            gm, pm, wg, wp = grid_margins(self, w)
        if gm > GM_INFINITE:   # a phase crossing of rounding noise at a huge frequency
            gm, wg = math.inf, math.nan
        return gm, pm, wg, wp

    def step_response(self, t):
        """Response to unit steps at ``t = 0`` of each input, from zero state.

        Exact on any grid (the input is constant: the state transition over
        each interval is the matrix exponential of the augmented system).

        Parameters
        ----------
        t : array_like, shape (k,)
            Increasing times, s, from 0.

        Returns
        -------
        ndarray, shape (k, p, m)
            ``out[i, :, j]``: outputs at ``t[i]`` for a unit step of input ``j``.
        """
        import scipy.linalg

        t = np.asarray(t, dtype=float)
        n, m, p = self.n_states, self.n_inputs, self.n_outputs
        out = np.empty((t.size, p, m))
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = self.A, self.B
        for j in range(m):
            x, tp = np.zeros(n), 0.0
            u = np.zeros(m)
            u[j] = 1.0
            for i, ti in enumerate(t):
                if ti != tp and n:
                    E = scipy.linalg.expm(M * (ti - tp))
                    x = E[:n, :n] @ x + E[:n, n:] @ u
                    tp = ti
                out[i, :, j] = self.C @ x + self.D @ u
        return out

    def __neg__(self):
        return LinearSystem(self.A, self.B, -self.C, -self.D, self.state_names,
                            self.input_names, self.output_names, self.operating_point)

    # -- export --------------------------------------------------------------
    def to_control(self):
        """A python-control ``StateSpace`` with the same matrices and names.

        Raises
        ------
        ImportError
            python-control is not installed (the message says
            ``pip install "blocksim[control]"``).
        """
        control = require_control()
        # python-control reads "a.b" in a signal name as "subsystem a, signal b"
        # inside interconnect(): dots are written as underscores there.
        clean = _control_names
        return control.ss(self.A, self.B, self.C, self.D,
                          states=clean(self.state_names), inputs=clean(self.input_names),
                          outputs=clean(self.output_names))

    def to_npz(self, path):
        """Write ``A``, ``B``, ``C``, ``D``, ``state_names``, ``input_names``,
        ``output_names`` (and the operating point ``t``, ``x_op``, ``u_op``,
        ``y_op`` when known) to a NumPy ``.npz`` file.

        Parameters
        ----------
        path : str or os.PathLike or file object
        """
        op = self.operating_point
        extra = {}
        for key, name in (("t", "t"), ("x", "x_op"), ("u", "u_op"), ("y", "y_op")):
            if key in op:
                extra[name] = np.asarray(op[key], dtype=float)
        np.savez(path, A=self.A, B=self.B, C=self.C, D=self.D,
                 state_names=np.array(self.state_names, dtype=str),
                 input_names=np.array(self.input_names, dtype=str),
                 output_names=np.array(self.output_names, dtype=str), **extra)

    @classmethod
    def from_npz(cls, path):
        """Read a file written by :meth:`to_npz`."""
        with np.load(path) as z:
            op = {k: z[n] for k, n in (("t", "t"), ("x", "x_op"), ("u", "u_op"), ("y", "y_op"))
                  if n in z}
            return cls(z["A"], z["B"], z["C"], z["D"], list(z["state_names"]),
                       list(z["input_names"]), list(z["output_names"]), op)


GM_INFINITE = 1e12
"""Gain margins above this ratio (240 dB) are reported as infinite."""


def grid_margins(lin, w=None):
    """``(gm, pm, wg, wp)`` of the SISO ``lin`` without python-control: the
    crossovers found on the grid ``w`` (rad/s) and refined by ``brentq``."""
    from scipy.optimize import brentq

    if w is None:
        w = np.logspace(-4, 4, 4000)
    G = lambda v: lin.frequency_response([v])[0, 0, 0]  # noqa: E731
    g = lin.frequency_response(w)[0, 0]
    mag = np.abs(g)
    ph = np.unwrap(np.angle(g))
    gm, wg, pm, wp = math.inf, math.nan, math.inf, math.nan
    for k in np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0):
        wk = brentq(lambda v: abs(G(v)) - 1.0, w[k], w[k + 1])
        pk = 180.0 + np.degrees(np.interp(wk, w, ph))
        pk = (pk + 180.0) % 360.0 - 180.0
        if abs(pk) < abs(pm):
            pm, wp = pk, wk
    for k in np.flatnonzero(np.diff(np.floor((ph + np.pi) / (2 * np.pi))) != 0):
        wk = brentq(lambda v: G(v).imag, w[k], w[k + 1]) if np.sign(
            g[k].imag) != np.sign(g[k + 1].imag) else 0.5 * (w[k] + w[k + 1])
        val = G(wk)
        if val.real < 0:
            gk = 1.0 / abs(val)
            if abs(math.log(gk)) < abs(math.log(gm)) if math.isfinite(gm) else True:
                gm, wg = gk, wk
    return gm, pm, wg, wp


def _names(names, k, stem):
    if names is None:
        return [f"{stem}[{i}]" for i in range(k)]
    names = [str(n) for n in names]
    if len(names) != k:
        raise ValueError(f"{len(names)} {stem} names for {k} {stem} entries")
    return names


def _control_names(names):
    return [n.replace(".", "_") for n in names]
