"""Periodic waveforms and uniform noise: SignalGenerator and UniformNoise.

The waveforms follow :mod:`scipy.signal` (``square``, ``sawtooth``,
``chirp``); their jumps and corners are breakpoints, so the solver lands on
them. The noise is held between sample hits and seeded like
:class:`~blocksim.blocks.sources.BandLimitedWhiteNoise`.
"""

from __future__ import annotations

import math

import numpy as np

from .base import Block, Param, register
from .checks import as_float, as_int, as_positive, as_vector, broadcast_params
from .sources import SampledNoise

__all__ = ["SignalGenerator", "UniformNoise"]

_WAVEFORMS = ("square", "sawtooth", "triangle", "chirp")


@register
class SignalGenerator(Block):
    """Square, sawtooth, triangle or linear-chirp waveform.

    Ports
    -----
    out : width of the broadcast ``amplitude`` and ``bias``.

    Parameters
    ----------
    waveform : str, default "square"
        ``"square"``, ``"sawtooth"``, ``"triangle"`` or ``"chirp"``.
    amplitude : float or array_like, default 1
        Peak value of the waveform (output units).
    frequency : float, default 1
        Frequency ``f`` in Hz, > 0 (the chirp's start frequency).
    phase : float, default 0
        Phase ``phi`` in rad added to ``2 pi f t``.
    duty : float, default 0.5
        Fraction of each period the square wave is high, ``0 < duty < 1``.
    target_frequency : float, default 10
        Chirp: frequency in Hz reached at ``target_time``, >= 0.
    target_time : float, default 1
        Chirp: time in s at which ``target_frequency`` is reached, > 0.
    bias : float or array_like, default 0
        Offset added to the waveform.

    Notes
    -----
    With ``theta = 2 pi f t + phi`` the output is ``bias + amplitude * w(t)``
    where ``w`` is ``scipy.signal.square(theta, duty)`` (``+1`` on the first
    ``duty`` of each period, ``-1`` after), ``scipy.signal.sawtooth(theta)``
    (rising from -1 to 1, then a jump back), ``scipy.signal.sawtooth(theta,
    0.5)`` (the symmetric triangle, -1 at the start of a period, +1 halfway),
    or for ``chirp`` ``cos(2 pi (f t + (f1 - f) t^2 / (2 t1)) + phi)``
    (``scipy.signal.chirp(t, f, t1, f1, phi=degrees(phi))``, linear). A
    period starts at ``t_k = (k - phi / (2 pi)) / f``. The square and
    sawtooth jumps are right-continuous breakpoints (the step ending there
    sees the value before the jump); the triangle's corners are breakpoints
    too.
    """

    outputs_of_time = True

    #: (the runs of a batch share the output: one call writes every row)
    batched = True

    parameters = (
        Param("waveform", "square", "square, sawtooth, triangle or chirp", "str"),
        Param("amplitude", 1.0, "peak value", "vector"),
        Param("frequency", 1.0, "frequency, Hz (> 0); the chirp's start frequency", "number"),
        Param("phase", 0.0, "phase added to 2 pi f t, rad", "number"),
        Param("duty", 0.5, "square: high fraction of the period (0 < duty < 1)", "number"),
        Param("target_frequency", 10.0, "chirp: frequency at target_time, Hz (>= 0)",
              "number"),
        Param("target_time", 1.0, "chirp: time of target_frequency, s (> 0)", "number"),
        Param("bias", 0.0, "offset added to the waveform", "vector"),
    )

    def setup(self):
        p = self.params
        wave = p["waveform"]
        if wave not in _WAVEFORMS:
            raise self.param_error("waveform", f"expected one of {_WAVEFORMS}, got {wave!r}")
        self.waveform = wave
        amp, bias = as_vector("amplitude", p["amplitude"]), as_vector("bias", p["bias"])
        self.amplitude, self.bias = broadcast_params(self, ("amplitude", "bias"), [amp, bias])
        self.f = as_positive("frequency", p["frequency"])
        self.phase = as_float("phase", p["phase"])
        duty = as_float("duty", p["duty"])
        if not 0 < duty < 1:
            raise self.param_error("duty", f"must be in (0, 1), got {duty}")
        self.duty = duty
        self.f1 = as_positive("target_frequency", p["target_frequency"], allow_zero=True)
        self.t1 = as_positive("target_time", p["target_time"])
        self.declare_ports(outputs={"out": self.amplitude.size})

    # Period starts and edges come from these expressions only, so the output
    # switches exactly at the floats handed to the solver as breakpoints.
    def _start(self, k):
        return (k - self.phase / (2 * math.pi)) / self.f

    def _edge(self, k):
        """The jump or corner inside period ``k`` (none for the sawtooth)."""
        frac = self.duty if self.waveform == "square" else 0.5
        return (k + frac - self.phase / (2 * math.pi)) / self.f

    def _period(self, t):
        k = math.floor(t * self.f + self.phase / (2 * math.pi))
        while t < self._start(k):
            k -= 1
        while t >= self._start(k + 1):
            k += 1
        return k

    def _wave(self, t):
        if self.waveform == "chirp":
            rate = (self.f1 - self.f) / self.t1
            return math.cos(2 * math.pi * (self.f * t + 0.5 * rate * t * t) + self.phase)
        k = self._period(t)
        if self.waveform == "square":
            return 1.0 if t < self._edge(k) else -1.0
        s = (t - self._start(k)) * self.f
        if self.waveform == "sawtooth":
            return -1.0 + 2.0 * s
        return -1.0 + 4.0 * s if t < self._edge(k) else 3.0 - 4.0 * s

    def breakpoints(self, t0, t_final):
        # a generator: the engine takes no more edges than its budget
        if self.waveform == "chirp":
            return
        k = self._period(t0)
        while self._start(k) <= t_final:
            if not self._start(k + 1) > self._start(k):
                raise self.param_error("frequency", "period below the resolution of the time "
                                       f"{self._start(k):g} s")
            edges = (self._start(k),) if self.waveform == "sawtooth" else \
                (self._start(k), self._edge(k))
            yield from (e for e in edges if t0 < e <= t_final)
            k += 1

    def output(self, t, x, u, y, work):
        y[0][:] = self.bias + self.amplitude * self._wave(t)

    kernel_functions = {"wave_value": "blocksim.blocks.table_kernels:wave_value"}

    def kernel(self, k):
        if k.what != "output":
            return False
        wave = k.local("wv")
        f, phase = k.param(self.f), k.param(self.phase)
        if self.waveform == "chirp":
            rate = k.param((self.f1 - self.f) / self.t1)
            k.line(f"{wave} = math.cos(2 * math.pi * ({f} * {k.t} + 0.5 * {rate} * {k.t} * "
                   f"{k.t}) + {phase})")
        else:
            kind = ("square", "sawtooth", "triangle").index(self.waveform)
            frac = k.param(self.duty if self.waveform == "square" else 0.5)
            k.line(f"{wave} = wave_value({k.t}, {f}, {phase}, {frac}, {kind})")
        for i, (b, a) in enumerate(zip(k.param(self.bias), k.param(self.amplitude))):
            k.line(f"{k.y('out', i)} = {b} + {a} * {wave}")
        return True


@register
class UniformNoise(SampledNoise):
    """Uniformly distributed random numbers, held over each sample interval.

    Ports
    -----
    out : width of the broadcast ``lower`` and ``upper``.

    Parameters
    ----------
    lower : float or array_like, default -1
        Lower bound of the distribution (output units).
    upper : float or array_like, default 1
        Upper bound, ``> lower``.
    sample_time : float, default 0.1
        Hold time ``Ts`` in s, > 0.
    seed : int, default 23341
        Seed of :func:`numpy.random.default_rng`, >= 0.

    States
    ------
    None (the generator lives in the per-run memory and is re-seeded at the
    start of every run, so two runs are bit-identical).

    Notes
    -----
    Seeded like :class:`~blocksim.blocks.sources.BandLimitedWhiteNoise`: a
    discrete block with sample time ``(Ts, 0)``; on ``[k Ts, (k+1) Ts)`` the
    output is ``lower + (upper - lower) * g_k`` with ``g_k =
    rng.random(w)`` the ``k``-th draw of ``rng =
    numpy.random.default_rng(seed)`` (sample-major, element-minor: element
    ``i`` of sample ``k`` is scalar draw ``k * w + i``), uniform on
    ``[lower, upper)``. ``k`` counts from ``t = 0`` whatever the start time;
    before ``t = 0`` the output is 0. Mean ``(lower + upper) / 2``, variance
    ``(upper - lower)^2 / 12``.
    """

    parameters = (
        Param("lower", -1.0, "lower bound", "vector"),
        Param("upper", 1.0, "upper bound (> lower)", "vector"),
        Param("sample_time", 0.1, "hold time Ts, s (> 0)", "number"),
        Param("seed", 23341, "seed of numpy.random.default_rng (int >= 0)", "int"),
    )

    def setup(self):
        lo, hi = as_vector("lower", self.params["lower"]), as_vector("upper", self.params["upper"])
        self.lower, self.upper = broadcast_params(self, ("lower", "upper"), [lo, hi])
        if np.any(self.upper <= self.lower):
            raise self.param_error("upper", f"must be > lower, got lower {self.lower.tolist()}"
                                   f", upper {self.upper.tolist()}")
        ts = as_positive("sample_time", self.params["sample_time"])
        self.seed = as_int("seed", self.params["seed"], minimum=0)
        self.sample_time = (ts, 0.0)
        self.set_feedthrough(())
        self.declare_ports(outputs={"out": self.lower.size})

    def _raw(self, rng, size):
        return rng.random(size)

    def _value(self, raw):
        return self.lower + (self.upper - self.lower) * raw
