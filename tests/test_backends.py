"""The generated back ends (python, numba) against the interpreted reference.

Every shipped diagram runs on every back end present and must give the
interpreted numbers to round-off; the choice of back end, its notes and
errors are checked too.
"""

from __future__ import annotations

import glob
import math
import os
import re

import numpy as np
import pytest

import blocksim
from blocksim.compile import backends
from blocksim.compile.codegen import generate
from blocksim.errors import NonFiniteError, OptionError, SimulationError
from blocksim.model import PortRef

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DIAGRAMS = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml"))
                  + glob.glob(os.path.join(ROOT, "diagrams", "examples", "*.yaml")))
HAS_NUMBA = backends.numba_available()


def _short(path, **extra):
    d = blocksim.load(path)
    sim = d.simulation
    t0 = float(sim.get("t0", 0.0))
    t_final = min(float(sim.get("t_final", 10.0)), t0 + 2.0)
    return d, dict(t_final=t_final, **extra)


def assert_same(a, b, tol=1e-12):
    """Equal logs: times (located crossings move with round-off), signals and states to
    ``tol`` relative to their size."""
    assert a.t.shape == b.t.shape
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=tol * (1.0 + np.max(np.abs(a.t))))
    assert set(a.signals) == set(b.signals)
    # A crossing is located to 1e-9 dt (fixed step) or 1e-12 t (adaptive): from
    # the first event on, the runs agree to that times the slopes, so the
    # tolerance there is 1000 tol.
    events = [e[0] for e in a.events]
    tight = a.t < min(events) - 1e-9 if events else np.ones(a.t.size, dtype=bool)
    for name in a.signals:
        x, y = np.asarray(a.signals[name]), np.asarray(b.signals[name])
        scale = 1.0 + np.nanmax(np.abs(x)) if x.size else 1.0
        np.testing.assert_allclose(y[tight], x[tight], rtol=0, atol=tol * scale, err_msg=name)
        np.testing.assert_allclose(y, x, rtol=0, atol=1e3 * tol * scale, err_msg=name)
    scale = 1.0 + (np.max(np.abs(a.states)) if a.states.size else 0.0)
    np.testing.assert_allclose(b.states[tight], a.states[tight], rtol=0, atol=tol * scale)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e3 * tol * scale)
    assert [e[1:] for e in a.events] == [e[1:] for e in b.events]


@pytest.mark.parametrize("path", DIAGRAMS, ids=lambda p: os.path.relpath(p, ROOT))
def test_python_backend_equals_interpreted(path):
    d, opts = _short(path)
    ref = blocksim.simulate(d, backend="interpreted", **opts)
    gen = blocksim.simulate(d, backend="python", **opts)
    assert ref.stats["backend"] == "interpreted"
    applies = backends.report(blocksim.compile_diagram(d))["python"]["ok"]
    assert gen.stats["backend"] == ("python" if applies else "interpreted")
    assert_same(ref, gen)


@pytest.mark.parametrize("path", DIAGRAMS, ids=lambda p: os.path.relpath(p, ROOT))
def test_generated_rk4_loop_equals_interpreted(path):
    """The generated fixed-step loop (advance) on every diagram, rk4 dt = 1e-3."""
    d, opts = _short(path, solver="rk4", dt=1e-3)
    opts["t_final"] = min(opts["t_final"], float(d.simulation.get("t0", 0.0)) + 1.0)
    try:
        ref = blocksim.simulate(d, backend="interpreted", **opts)
    except blocksim.BlocksimError as err:   # e.g. a Zeno example refused the same way
        with pytest.raises(type(err)):
            blocksim.simulate(d, backend="python", **opts)
        return
    gen = blocksim.simulate(d, backend="python", **opts)
    assert_same(ref, gen, tol=1e-11)


#: One of each kind of kernel under numba (compiling takes seconds): saturation and sines
#: (Rohrs), the delay, Function, NonlinearSystem, Observer and ASDSplit (Example 6), the
#: sampled noise (two-cart); the blocks none of them has are in :func:`kernel_blocks` and
#: tests/test_backends_crossing.py. The paper's three share the xdist worker of
#: tests/test_paper.py's full runs of the same plans (its groups), so each plan is
#: compiled once in the suite.
NUMBA_DIAGRAMS = {"rohrs.yaml": "paper:rohrs", "nonlinear.yaml": "paper:nonlinear",
                  "two_cart.yaml": "paper:two_cart"}


def _numba_params():
    return [pytest.param(p, id=os.path.basename(p),
                         marks=[pytest.mark.xdist_group(NUMBA_DIAGRAMS[os.path.basename(p)])])
            for p in DIAGRAMS if os.path.basename(p) in NUMBA_DIAGRAMS]


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("path", _numba_params())
def test_numba_backend_equals_interpreted(path):
    d, opts = _short(path, solver="rk4", dt=1e-3)
    many = os.path.basename(path) == "two_cart.yaml"
    if many:
        # its corners switched in the loop itself (its full runs switch hundreds)
        opts["t_final"] = 5.0
    ref = blocksim.simulate(d, backend="interpreted", **opts)
    gen = blocksim.simulate(d, backend="numba", **opts)
    assert gen.stats["backend"] == "numba", gen.stats["warnings"]
    assert_same(ref, gen, tol=1e-11)
    assert len(gen.events) == len(ref.events)
    if many:
        assert gen.stats["loop_events"] >= 20
        py = blocksim.simulate(d, backend="python", **opts)      # (the python loop's: always)
        assert py.stats["loop_events"] == gen.stats["loop_events"]
        assert_same(ref, py, tol=1e-11)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("user_dir", [False, True], ids=["beside", "NUMBA_CACHE_DIR"])
def test_the_cache_is_looked_up_where_numba_writes_it(user_dir, tmp_path, monkeypatch):
    """``is_cached`` looks for numba's index files where numba's own locator puts them:
    beside the plan modules, or under ``$NUMBA_CACHE_DIR`` where that is set (else an
    adaptive run would never find a fixed-step module compiled already)."""
    from numba.core import caching, config

    monkeypatch.setenv("BLOCKSIM_CACHE", str(tmp_path / "plans"))
    module = os.path.join(backends.cache_dir(), "plan_0123.py")
    if user_dir:
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
        monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "numba"))
        expected = caching.UserProvidedCacheLocator(lambda: None, module).get_cache_path()
    else:
        monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
        expected = caching.InTreeCacheLocator(lambda: None, module).get_cache_path()
    assert backends.numba_index_dir() == expected


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.xdist_group(NUMBA_DIAGRAMS["nonlinear.yaml"])
def test_numba_adaptive_rhs_is_the_loops_f(monkeypatch):
    """An adaptive solver's RHS is the loop's ``_f``, called through its address
    (``loop_generic.rhs_at``) over a frame of the delay's history, made again where its
    arrays are replaced as it grows in the run (the delay's packed arrays are otherwise
    the same from call to call); a plan compiled for fixed steps serves adaptive ones
    without compiling again."""
    d, _ = _short(os.path.join(ROOT, "diagrams", "nonlinear.yaml"))
    d.blocks["plant.delay"].capacity = 8      # (its least: the history grows in the run)
    plan = blocksim.compile_diagram(d)
    fixed, _ = backends.new_context(plan, 0.0, True, ["numba"], "rk4")   # (compiled)
    adaptive, _ = backends.new_context(plan, 0.0, True, ["numba"], None)
    assert adaptive.source is fixed.source and not adaptive.can_advance
    histories, contexts = [], []
    real = backends.GeneratedContext._rhs_frame

    def spy(ctx, arrays):
        histories.append(arrays[0].ctypes.data)       # (the delay's times)
        contexts.append(ctx)
        return real(ctx, arrays)

    monkeypatch.setattr(backends.GeneratedContext, "_rhs_frame", spy)
    opts = dict(solver="RK45", t_final=5.0, rtol=1e-8, atol=1e-10)
    ref = blocksim.simulate(plan, backend="interpreted", **opts)
    gen = blocksim.simulate(plan, backend="numba", **opts)
    assert gen.stats["backend"] == "numba", gen.stats["warnings"]
    assert len(set(histories)) == len(histories) > 1      # (made again only as it grew)
    assert gen.stats["rhs_evaluations"] > 10 * len(histories)
    assert not contexts[-1]._rhs_moving
    assert_same(ref, gen, tol=1e-8)


def test_an_adaptive_run_takes_the_fixed_step_module_where_it_is_compiled(monkeypatch):
    """numba: an adaptive run uses the fixed-step module of its plan where numba has
    compiled it (its ``_f`` is the RHS), else a module of ``_f`` alone, which compiles
    less (no loop passes). Generation only: nothing is compiled here."""
    d, _ = _short(os.path.join(ROOT, "diagrams", "rohrs.yaml"))
    plan = blocksim.compile_diagram(d)
    ctx = plan.new_context(0.0)
    loop = backends._generated(plan, ctx, "numba", True, "rk4")
    assert "def witness(" in loop.text and "def _f(" in loop.text
    assert backends._generated(plan, ctx, "numba", True, "euler") is loop
    monkeypatch.setattr(backends, "is_cached", lambda src: False)
    alone = backends._generated(plan, ctx, "numba", True, None)
    assert "def _f(" in alone.text and "def witness(" not in alone.text
    assert not alone.has_advance
    monkeypatch.setattr(backends, "is_cached", lambda src: src is loop)
    assert backends._generated(plan, ctx, "numba", True, None) is loop


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.xdist_group(NUMBA_DIAGRAMS["nonlinear.yaml"])
def test_numba_adaptive_rhs_forgets_the_memo_of_f_between_calls():
    """``_f`` keeps the outputs of time per stage time (the delayed input here); called
    as an adaptive solver's RHS, it evaluates them again at every call: an accepted
    point in between adds to the delay's history, and the same time then gives
    another delayed value, as the interpreted context gives."""
    d, _ = _short(os.path.join(ROOT, "diagrams", "nonlinear.yaml"))
    plan = blocksim.compile_diagram(d)
    y0 = plan.x0.copy()
    y1 = y0 + 0.3          # (another controller state: another input u = z at t = 0.1)
    got = []
    for dialects in ([], ["numba"]):
        ctx, why = backends.new_context(plan, 0.0, True, dialects, None)
        assert getattr(ctx, "backend", "interpreted") == (dialects or ["interpreted"])[0], why
        ctx.major(0.0, y0)
        before = ctx.rhs(0.15, y1).copy()       # u(0.05): the history's only point, u(0)
        ctx.major(0.1, y1)
        got.append((before, ctx.rhs(0.15, y1).copy()))   # between u(0) and u(0.1)
    (ref_before, ref_after), (before, after) = got
    assert np.max(np.abs(ref_after - ref_before)) > 1e-3
    np.testing.assert_allclose(before, ref_before, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(after, ref_after, rtol=1e-12, atol=1e-12)


def kernel_blocks():
    """The kernels no shipped numba diagram above has, in one plan: a FromExpression
    source with a kink (the cruise control's hill), an Integrator with limits under
    it, a thermostat (a Relay with hysteresis around a lag), a bouncing ball (an
    Integrator reset by its position's crossing, to the input ``-0.8 v``), and a Ramp,
    a Clock, an Abs and a Sign (their kink and jump at the ramp's and the hill's zero),
    two limited PIDs around a lag (filtered derivative with back-calculation, and PI
    without anti-windup), and a MinMax of three of these signals."""
    d = blocksim.Diagram("kernels")
    d.add("hill", "FromExpression", expression="2.0*clip(t - 0.3, 0, 1) - 1.0",
          breakpoints=[0.3, 1.3])
    d.add("windup", "Integrator", lower=-0.2, upper=0.25)
    d.connect("hill.out", "windup.in")
    d.add("room", "TransferFunction", num=[1.0], den=[0.2, 1.0])
    # the relay is "on" (heater off) from T >= 0.7 until T <= 0.3
    d.add("heater", "Relay", on_point=0.7, off_point=0.3, on_value=0.0, off_value=1.0)
    d.add("amb", "Sum", signs="+-")
    d.connect("room.out", "heater.in")
    d.connect("heater.out", "amb.in1")
    d.connect("windup.out", "amb.in2")
    d.connect("amb.out", "room.in")
    d.add("g", "Constant", value=-9.81)
    d.add("vel", "Integrator", x0=0.0, reset="falling", reset_to="input")
    d.add("pos", "Integrator", x0=1.0)
    d.add("bounce", "Gain", K=-0.8)
    d.connect("g.out", "vel.in")
    d.connect("vel.out", "pos.in")
    d.connect("pos.out", "vel.reset")
    d.connect("vel.out", "bounce.in")
    d.connect("bounce.out", "vel.x_reset")
    d.add("ramp", "Ramp", slope=2.0, start=0.4, initial=-0.5)
    d.add("clock", "Clock")
    d.add("abs", "Abs")
    d.add("sign", "Sign")
    d.add("mix", "Sum", signs="+++")
    d.add("lag", "TransferFunction", num=[1.0], den=[0.1, 1.0])
    d.connect("ramp.out", "abs.in")
    d.connect("hill.out", "sign.in")
    d.connect("abs.out", "mix.in1")
    d.connect("sign.out", "mix.in2")
    d.connect("clock.out", "mix.in3")
    d.connect("mix.out", "lag.in")
    add_limited_pids(d, "hill.out", ("plant", "plant2"), (-1.0, 1.5), (-0.5, 0.5))
    d.add("mm", "MinMax", function="max", inputs=3)
    d.connect("hill.out", "mm.in1")
    d.connect("ramp.out", "mm.in2")
    d.connect("windup.out", "mm.in3")
    for name in ("hill", "windup", "room", "heater", "vel", "pos", "abs", "sign", "lag",
                 "mm"):
        d.name_signal(name, f"{name}.out")
    return d


def add_limited_pids(d, reference, plants, pid_limits, pi_limits):
    """Two limited PIDs tracking ``reference`` around lags named ``plants``: ``pid``
    (filtered derivative, back-calculation) on 1/(0.5 s^2 + s + 1) and ``pi`` (no
    anti-windup) on 1/(0.3 s + 1); their outputs logged as ``pid`` and ``pi``."""
    d.add("pid", "PID", Kp=4.0, Ki=6.0, Kd=0.3, N=20.0, lower=pid_limits[0],
          upper=pid_limits[1], anti_windup="back_calculation", Kb=2.0, b=0.8)
    d.add("pi", "PID", Kp=2.0, Ki=3.0, lower=pi_limits[0], upper=pi_limits[1])
    d.add(plants[0], "TransferFunction", num=[1.0], den=[0.5, 1.0, 1.0])
    d.add(plants[1], "TransferFunction", num=[1.0], den=[0.3, 1.0])
    for pid, plant in zip(("pid", "pi"), plants):
        d.connect(reference, f"{pid}.r")
        d.connect(f"{plant}.out", f"{pid}.y")
        d.connect(f"{pid}.u", f"{plant}.in")
        d.name_signal(pid, f"{pid}.u")


KERNEL_OPTS = dict(solver="rk4", dt=1e-3, t_final=1.5)
KERNEL_GROUP = pytest.mark.xdist_group("kernel_blocks")     # one interpreted reference


@pytest.fixture(scope="module")
def kernel_reference():
    return blocksim.simulate(kernel_blocks(), backend="interpreted", **KERNEL_OPTS)


@KERNEL_GROUP
@pytest.mark.parametrize("backend", ["python"] + (["numba"] if HAS_NUMBA else []))
def test_kernel_blocks_equal_interpreted(kernel_reference, backend, monkeypatch):
    # (the driver locates these crossings: the limited and reset integrators have no
    # "mode" kernel; numba's own locate from the first one, not the python module's)
    monkeypatch.setattr(backends, "PY_LOCATE_CROSSINGS", 0)
    d = kernel_blocks()
    rep = backends.report(blocksim.compile_diagram(d), method="rk4")
    assert rep[backend]["ok"] and rep[backend]["fallbacks"] == {}
    kinds = {e[1] for e in kernel_reference.events}
    # limits, switches, bounces, the kink and the jump
    assert {"windup", "heater", "vel", "abs", "sign", "pid", "pi", "mm"} <= kinds, kinds
    res = blocksim.simulate(d, backend=backend, **KERNEL_OPTS)
    assert res.stats["backend"] == backend
    assert_same(kernel_reference, res, tol=1e-11)


@KERNEL_GROUP
def test_kernel_blocks_with_location_off_on_python():
    """The unlocked kernels: the branches chosen at every evaluation (Abs, Sign, the
    PIDs' limits), the relay's and the limited integrator's at accepted points."""
    opts = dict(KERNEL_OPTS, zero_crossings=False)
    ref = blocksim.simulate(kernel_blocks(), backend="interpreted", **opts)
    res = blocksim.simulate(kernel_blocks(), backend="python", **opts)
    assert res.stats["backend"] == "python" and ref.warnings == res.warnings
    assert_same(ref, res, tol=1e-11)


def more_kernel_blocks():
    """The kernels of sources with breakpoints, tables, discrete and step-memory blocks,
    in one plan: a Pulse and a SignalGenerator of each waveform (jumps, corners and a
    chirp), a Quantizer, Lookup1D tables (linear with linear extrapolation, "next" and
    "nearest", and one with extrapolation error whose input stays inside), Lookup2Ds
    (clip, and error with the inputs inside), FromTables (a jump, held and linearly
    extended ends; zero outside), DiscreteIntegrators (trapezoidal with limits, forward
    and backward Euler), a Memory, a Backlash of a triangle and of two cosines,
    RateLimiters of a sine and of pulses, Products with quotients (by a varying
    divisor of width 2, broadcast, and a single input's reciprocal) and a PID with
    clamping anti-windup (saturated for part of the run, its integral held while the
    error pushes further out, released while still saturated), all integrated."""
    d = blocksim.Diagram("more_kernels")
    d.add("sine", "Sine", amplitude=1.3, frequency=5.0, phase=0.2)
    d.add("cos", "Sine", amplitude=[0.8, 1.1], frequency=3.0, phase=1.0, bias=0.1)
    d.add("pulse", "Pulse", amplitude=[1.0, -0.5], period=0.3, duty_cycle=40.0,
          phase_delay=0.1)
    waves = {"square": dict(duty=0.3, frequency=2.0, phase=0.4),
             "sawtooth": dict(frequency=1.7, amplitude=[1.0, 2.0], bias=0.2),
             "triangle": dict(frequency=2.5, phase=-0.3, amplitude=0.9),
             "chirp": dict(frequency=0.5, target_frequency=3.0, target_time=1.0, phase=0.3)}
    for wave, opts in waves.items():
        d.add(wave, "SignalGenerator", waveform=wave, **opts)
    d.add("quant", "Quantizer", interval=0.25)
    d.connect("sine.out", "quant.in")
    d.add("lut", "Lookup1D", x=[-1.0, -0.2, 0.3, 1.0], y=[0.5, -0.4, 0.2, 1.5],
          extrapolation="linear")
    d.add("lut_next", "Lookup1D", x=[-1.0, 0.0, 0.5, 1.0], y=[1.0, 2.0, -1.0, 0.5],
          interpolation="next")
    d.add("lut_near", "Lookup1D", x=[-0.5, 0.0, 0.6], y=[1.0, -1.0, 0.5],
          interpolation="nearest")
    d.connect("sine.out", "lut.in")
    d.connect("cos.out", "lut_next.in")
    d.connect("triangle.out", "lut_near.in")
    d.add("lut2", "Lookup2D", x=[-1.0, 0.0, 1.0], y=[-0.5, 0.5, 1.0],
          z=[[0.0, 1.0, 2.0], [1.0, -1.0, 0.5], [2.0, 0.0, 3.0]])
    d.connect("sine.out", "lut2.in1")
    d.connect("cos.out", "lut2.in2")
    d.add("table", "FromTable", time=[0.0, 0.2, 0.5, 0.5, 0.9, 1.2],
          values=[[0.0, 1.0], [1.0, 0.5], [0.3, 0.0], [1.5, -1.0], [0.2, 0.4], [0.8, 0.1]],
          extrapolation="linear")
    d.add("table0", "FromTable", time=[0.1, 0.4, 1.0], values=[1.0, -1.0, 2.0],
          extrapolation="zero")
    d.add("dint", "DiscreteIntegrator", method="trapezoidal", gain=2.0, lower=-0.3,
          upper=0.25, sample_time=0.05, offset=0.01)
    d.add("dint_f", "DiscreteIntegrator", method="forward_euler", x0=0.1, sample_time=0.03)
    d.add("dint_b", "DiscreteIntegrator", method="backward_euler", gain=-1.0,
          x0=[0.0, 0.5], lower=[-1.0, 0.0], sample_time=0.07)
    d.connect("sine.out", "dint.in")
    d.connect("square.out", "dint_f.in")
    d.connect("cos.out", "dint_b.in")
    d.add("mem", "Memory", initial=[0.5, -0.5])
    d.connect("cos.out", "mem.in")
    d.add("lash", "Backlash", deadband=0.4, initial=0.1)
    d.add("lash2", "Backlash", deadband=[0.3, 0.0], initial=[0.0, 0.2])
    d.connect("triangle.out", "lash.in")
    d.connect("cos.out", "lash2.in")
    # rate limiters: a sine steeper than the rates (entering by the secant rule, leaving
    # located) and pulses (jumps: ramps from the jump), one with infinite rates
    d.add("rl", "RateLimiter", rising=2.0, falling=-3.0)
    d.add("rl2", "RateLimiter", rising=[20.0, float("inf")], falling=[-float("inf"), -10.0],
          initial=[0.2, -0.1])
    d.connect("sine.out", "rl.in")
    d.connect("pulse.out", "rl2.in")
    # extrapolation error, the inputs inside the tables (|sine| <= 1.3, cos in [-1, 1.2])
    d.add("lut_err", "Lookup1D", x=[-1.5, -0.2, 0.3, 1.5], y=[0.5, -0.4, 0.2, 1.5],
          extrapolation="error")
    d.add("lut2_err", "Lookup2D", x=[-1.5, 0.0, 1.5], y=[-1.2, 0.5, 1.3],
          z=[[0.0, 1.0, 2.0], [1.0, -1.0, 0.5], [2.0, 0.0, 3.0]], extrapolation="error")
    d.connect("sine.out", "lut_err.in")
    d.connect("sine.out", "lut2_err.in1")
    d.connect("cos.out", "lut2_err.in2")
    # quotients: sine / den (den in [1.0, 2.0] and [1.7, 2.3]) and 1 / (den1 den2)
    d.add("den", "Sine", amplitude=[0.5, 0.3], frequency=3.0, bias=[1.5, 2.0])
    d.add("quot", "Product", inputs="*/")
    d.add("recip", "Product", inputs="/")
    d.connect("sine.out", "quot.in1")
    d.connect("den.out", "quot.in2")
    d.connect("den.out", "recip.in1")
    # clamping: b = 0, so that P = -Kp y saturates the output while the error r - y
    # changes sign (the clamp released and set again while saturated)
    d.add("pidc", "PID", Kp=2.0, Ki=1.0, Kd=0.05, N=30.0, b=0.0, lower=-0.8, upper=0.8,
          anti_windup="clamping")
    d.connect("sine.out", "pidc.r")
    d.connect("triangle.out", "pidc.y")
    scalars = ["pulse", "square", "sawtooth", "triangle", "chirp", "quant", "lut",
               "lut_next", "lut_near", "lut2", "table", "table0", "dint", "dint_f", "dint_b",
               "mem", "lash", "lash2", "rl", "rl2", "lut_err", "lut2_err", "quot", "recip"]
    for name in scalars:
        d.name_signal(name, f"{name}.out")
    # every signal integrated alone (states: numba compiles only plans with some; a
    # sum's round-off would move an adaptive solver's steps)
    for name in scalars:
        d.add(f"int_{name}", "Integrator")
        d.connect(f"{name}.out", f"int_{name}.in")
    d.name_signal("pidc", "pidc.u")
    return d


MORE_BLOCKS = ("Pulse", "SignalGenerator", "Quantizer", "Lookup1D", "Lookup2D", "FromTable",
               "DiscreteIntegrator", "Memory", "Backlash", "RateLimiter", "Product", "PID")


@KERNEL_GROUP
@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("solver, location", [("rk4", True), ("RK45", False)],
                         ids=["rk4-location_on", "RK45-location_off"])
def test_more_kernel_blocks_on_numba_equal_interpreted(solver, location, monkeypatch):
    """Pulse, SignalGenerator, Quantizer, the lookup tables (extrapolation error
    included), FromTable, DiscreteIntegrator, Memory, Backlash, RateLimiter, Product
    quotients and a PID with clamping on numba (their kernels, no method called),
    against the interpreted run: the generated loop with its crossings (every pass
    locked), and scipy's steps over the unlocked outputs (each case compiles a module
    of its own, seconds each). The plan packs 33 memory arrays: more than a call of 30
    arguments could pass one by one."""
    d = more_kernel_blocks()
    plan = blocksim.compile_diagram(d)
    rep = backends.report(plan, method="rk4")
    assert rep["numba"]["ok"], rep["numba"]
    types = {type(b).type_name for b in plan.diagram.blocks.values()}
    assert set(MORE_BLOCKS) <= types
    src = generate(plan, plan.new_context(0.0), "numba", method="rk4")
    assert src.nan_errors == ["lut2_err", "lut_err"] and not src.fallbacks
    opts = dict(solver=solver, t_final=1.5, zero_crossings=location)
    # (coarse: the run is compared with the interpreted one, not with a truth; the
    # sample times are off the rk4 grid, so the loop splits steps at the hits too)
    opts.update(dict(dt=4e-3) if solver == "rk4" else dict(rtol=1e-4, atol=1e-6))
    ref = blocksim.simulate(more_kernel_blocks(), backend="interpreted", **opts)
    from blocksim.compile import loop_generic
    real, calls = loop_generic.rhs_with, []

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(loop_generic, "rhs_with", counted)
    gen = blocksim.simulate(more_kernel_blocks(), backend="numba", **opts)
    assert gen.stats["backend"] == "numba", gen.stats["warnings"]
    # (its memory blocks pack new arrays at every call: their addresses are written
    # into the RHS's frame in compiled code)
    assert (len(calls) > 100) == (solver == "RK45")
    assert ref.warnings == gen.warnings
    if location:
        kinds = {e[1] for e in ref.events}
        assert {"quant", "lut", "lut_next", "lut_near", "lut2", "lash", "lash2", "rl",
                "rl2", "lut_err", "lut2_err", "pidc"} <= kinds, kinds
    # the PID clamps: saturated for part of the run, its integral held (exactly) over
    # some saturated steps and moving over others (the error pulling back)
    saturated = np.abs(np.asarray(ref["pidc"])) >= 0.8
    held = np.diff(ref.states[:, ref.state_names.index("pidc[0]")]) == 0.0
    steps = saturated[1:] & saturated[:-1]
    assert 0.2 < saturated.mean() < 0.8, saturated.mean()
    assert (steps & held).sum() > 20 and (steps & ~held).sum() > 20
    assert_same(ref, gen, tol=1e-11)


def lookup_error_plan(table):
    """A table with extrapolation error whose input leaves it, and an integrated clock.

    ``"1d"``: a Lookup1D of a sine that is zero at every point of the rk4 grid
    ``dt = 0.01`` and +-1 at the steps' midpoints: only a stage leaves the table
    ``[-0.5, 0.5]``, and its output feeds no state. ``"2d"``: a Lookup2D whose first
    input, a sine, leaves ``x`` in ``[-1.2, 1]`` near t = 0.137; its output integrated."""
    d = blocksim.Diagram(f"lookup_error_{table}")
    d.add("clock", "Clock")
    d.add("int", "Integrator")
    d.connect("clock.out", "int.in")
    if table == "1d":
        d.add("fast", "Sine", amplitude=1.0, frequency=math.pi / 0.01)
        d.add("lut", "Lookup1D", x=[-0.5, 0.0, 0.5], y=[1.0, 0.0, 2.0], extrapolation="error")
        d.connect("fast.out", "lut.in")
        d.name_signal("lut", "lut.out")
        return d
    d.add("sine", "Sine", amplitude=1.3, frequency=5.0, phase=0.2)
    d.add("c", "Constant", value=0.2)
    d.add("lut", "Lookup2D", x=[-1.2, 0.0, 1.0], y=[-0.5, 0.5, 1.0],
          z=[[0.0, 1.0, 2.0], [1.0, -1.0, 0.5], [2.0, 0.0, 3.0]], extrapolation="error")
    d.connect("sine.out", "lut.in1")
    d.connect("c.out", "lut.in2")
    d.add("int_lut", "Integrator")
    d.connect("lut.out", "int_lut.in")
    return d


@pytest.mark.parametrize("table, opts", [("1d", dict(solver="rk4", dt=0.01)),
                                         ("2d", dict(solver="RK45"))], ids=["1d-rk4", "2d-RK45"])
def test_a_table_left_fails_alike_on_every_back_end(table, opts):
    """Extrapolation error: the interpreted method's located error on every back end, at
    the same evaluation (numba's kernel writes NaN there; its loop hands the stage's
    step to the driver, its RHS is evaluated again through the methods). Each case
    compiles a tiny module (seconds)."""
    errors = {}
    for backend in ["interpreted", "python"] + (["numba"] if HAS_NUMBA else []):
        with pytest.raises(SimulationError) as info:
            blocksim.simulate(lookup_error_plan(table), backend=backend, t_final=0.5, **opts)
        err = info.value
        assert err.result.stats["backend"] == backend
        errors[backend] = (type(err), str(err), err.block, float(err.time))
    assert len(set(errors.values())) == 1, errors
    kind, message, block, time = errors["interpreted"]
    assert kind is SimulationError and block == "lut"
    assert "outside the table's x range" in message
    if table == "1d":
        assert time == 0.005 and "input 1 is outside" in message    # the first midpoint
    if not HAS_NUMBA or table != "1d":
        return
    # a NaN the numba kernel wrote at a point: the methods evaluated again raise the
    # error; a NaN of another origin is still reported as non-finite
    plan = blocksim.compile_diagram(lookup_error_plan(table))
    ctx, why = backends.new_context(plan, 0.0, True, ["numba"], "rk4")
    assert ctx.backend == "numba", why
    lut = plan.signal_slices[PortRef("lut", "out")]
    ctx.s[lut] = np.nan
    with pytest.raises(SimulationError, match="outside the table") as info:
        ctx.check_finite(0.005)
    assert not isinstance(info.value, NonFiniteError) and info.value.block == "lut"
    ctx.x[:] = np.nan
    with pytest.raises(NonFiniteError) as info:
        ctx.check_finite(0.01)
    assert info.value.block == "int"


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
def test_one_numba_loop_serves_every_plan():
    """numba compiles a plan's passes only: the fixed-step loop is loop_generic's, one
    compilation for plans of other structures, memory and methods (a plan's module
    has no loop of its own)."""
    from blocksim.compile import loop_generic

    for name, solver in (("rohrs", "rk4"), ("nonlinear", "heun"), ("two_cart", "euler")):
        d = blocksim.load(os.path.join(ROOT, "diagrams", f"{name}.yaml"))
        res = blocksim.simulate(d, backend="numba", solver=solver, dt=1e-3, t_final=0.3)
        assert res.stats["backend"] == "numba", res.stats["warnings"]
        plan = blocksim.compile_diagram(blocksim.load(os.path.join(ROOT, "diagrams",
                                                                   f"{name}.yaml")))
        ctx = plan.new_context(0.0)
        text = generate(plan, ctx, "numba", method=solver).text
        assert "def advance" not in text and "def locate" not in text
        assert "@cfunc" in text
    assert len(loop_generic.advance.signatures) == 1


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("dt", [1e-3, 4e-3], ids=["delay_longer_than_dt", "dt_longer"])
def test_numba_keeps_outputs_of_time_per_stage_time(dt):
    """``_f`` evaluates the outputs of time (sources, a transport delay) once per stage
    time and forgets them where memory changes: the same run as the interpreted one,
    where the delay reads its newest point (a step longer than the delay, its value
    extrapolated, changes when the step's point is pushed: at a crossing the loop
    takes, the point is evaluated again at its time after the push) and where it
    does not; a delay of zero (feedthrough) is evaluated each time."""
    def diagram():
        d = blocksim.Diagram("memo")
        d.add("src", "Sine", amplitude=3.0, frequency=30.0, phase=0.3)
        d.add("step", "Step", time=0.0123, final=2.0)
        d.add("sum", "Sum", signs="++-")
        d.add("sat", "Saturation", lower=-0.8, upper=0.8)   # (crossings in the loop)
        d.add("x", "Integrator")
        d.add("dl", "Delay", delay=2.5e-3)
        d.add("same", "Delay", delay=0.0)          # the identity: feedthrough
        d.add("g", "Gain", K=3.0)
        d.connect("src.out", "sum.in1")
        d.connect("step.out", "sum.in2")
        d.connect("dl.out", "sum.in3")
        d.connect("sum.out", "sat.in")
        d.connect("sat.out", "x.in")
        d.connect("x.out", "same.in")
        d.connect("same.out", "g.in")
        d.connect("g.out", "dl.in")
        return d
    plan = blocksim.compile_diagram(diagram())
    src = generate(plan, plan.new_context(0.0), "numba", method="rk4")
    assert src.memo_size == 4          # the time, src, step and dl
    assert "MEMO[0] = math.nan" in src.text.split("def _step")[1]
    opts = dict(solver="rk4", dt=dt, t_final=0.6)
    ref = blocksim.simulate(diagram(), backend="interpreted", **opts)
    gen = blocksim.simulate(diagram(), backend="numba", **opts)
    assert gen.stats["backend"] == "numba", gen.stats["warnings"]
    assert ref.warnings == gen.warnings
    assert bool(ref.warnings) == (dt > 2.5e-3)
    assert gen.stats["loop_events"] >= 4
    assert_same(ref, gen, tol=1e-12)


def switching_loop(delay=0.05):
    """A relay (modes with memory: hysteresis), a saturation, a dead zone, a switch and
    an abs around an integrator and a transport delay (``on_step`` memory); the relay
    reads the integrator through a hold, so it switches at sample hits (breakpoints)."""
    d = blocksim.Diagram("switching")
    d.add("src", "Sine", amplitude=2.0, frequency=9.0, phase=0.4)
    d.add("sum", "Sum", signs="+-")
    d.add("sat", "Saturation", lower=-0.7, upper=0.9)
    d.add("x", "Integrator")
    d.add("relay", "Relay", on_point=0.05, off_point=-0.05, on_value=1.0, off_value=-1.0)
    d.add("dz", "DeadZone", start=-0.02, end=0.03)
    d.add("abs", "Abs")
    d.add("pick", "Switch", threshold=0.0)
    d.add("dl", "Delay", delay=delay)
    d.add("y", "Integrator")
    d.connect("src.out", "sum.in1")
    d.connect("dl.out", "sum.in2")
    d.connect("sum.out", "sat.in")
    d.connect("sat.out", "x.in")
    d.add("hold", "ZeroOrderHold", sample_time=0.0125)
    d.connect("x.out", "hold.in")
    d.connect("hold.out", "relay.in")
    d.connect("x.out", "dz.in")
    d.connect("dz.out", "abs.in")
    d.connect("relay.out", "pick.in1")
    d.connect("x.out", "pick.control")
    d.connect("abs.out", "pick.in2")
    d.connect("pick.out", "dl.in")
    d.connect("pick.out", "y.in")
    return d


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
def test_numba_switches_in_its_loop_with_location_off():
    """Location off: the numba loop switches modes at the accepted point past a crossing
    itself (on_step, the modes settled, on_step again, as the driver does; on a sample
    hit, the modes chosen there), and the run counts each switch as not located: the
    same run, events and summary as the interpreted one, on a plan of relays, limits
    and switches. With a delay shorter than the step, the delay's value at a switching
    point changes when the point is pushed (``_f``'s memo is forgotten there). (The
    noisy two-cart's ensembles run this way: bench/ensembles.py checks run 0 against
    its single run.)"""
    cases = [(switching_loop, dict(dt=1e-3)),
             (lambda: switching_loop(delay=6e-4), dict(dt=1e-3))]
    for make, extra in cases:
        opts = dict(solver="rk4", zero_crossings=False, t_final=1.5, **extra)
        plan = blocksim.compile_diagram(make())
        assert backends.report(plan, method="rk4", zero_crossings=False)["numba"]["events"] \
            is None
        ref = blocksim.simulate(make(), backend="interpreted", **opts)
        gen = blocksim.simulate(make(), backend="numba", **opts)
        assert gen.stats["backend"] == "numba", gen.stats["warnings"]
        assert gen.stats["loop_events"] >= 10
        assert {e[2] for e in ref.events} == {"unlocated"}
        assert ref.events == gen.events
        assert ref.warnings == gen.warnings and "were not located" in ref.warnings[0]
        assert_same(ref, gen, tol=1e-11)
    assert "extrapolated" in " ".join(ref.warnings)          # (the shorter delay)


def test_source_depends_on_structure_not_values():
    """Parameters enter through P: another theta gives the same source."""
    path = os.path.join(ROOT, "diagrams", "rohrs.yaml")
    texts, params = [], []
    for theta in (-2.0, 1.5):
        d = blocksim.load(path, overrides={"theta": theta})
        plan = blocksim.compile_diagram(d)
        src = generate(plan, plan.new_context(0.0), "python", method="rk4")
        texts.append(src.text)
        params.append(src.params)
        assert repr(theta) not in src.text
    assert texts[0] == texts[1]
    assert not np.array_equal(params[0], params[1])


def test_unknown_backend_is_refused():
    d = blocksim.load(DIAGRAMS[0])
    with pytest.raises(OptionError, match="unknown backend 'pyhton'.*python"):
        blocksim.simulate(d, backend="pyhton", t_final=0.1)


def test_numba_missing_names_the_pip_command(monkeypatch):
    monkeypatch.setattr(backends, "numba_available", lambda: False)
    d = blocksim.load(DIAGRAMS[0])
    with pytest.raises(OptionError, match=r"pip install 'blocksim\[fast\]'"):
        blocksim.simulate(d, backend="numba", t_final=0.1)


def test_auto_picks_by_run_length(monkeypatch):
    monkeypatch.setattr(backends, "numba_available", lambda: False)
    path = os.path.join(ROOT, "diagrams", "rohrs.yaml")
    d = blocksim.load(path)
    short = blocksim.simulate(d, solver="rk4", dt=1e-3, t_final=0.1)
    long = blocksim.simulate(d, solver="rk4", dt=1e-3, t_final=2.0)
    assert short.stats["backend"] == "interpreted"
    assert long.stats["backend"] == "python"


def test_a_backend_that_does_not_apply_says_so():
    """An algebraic loop solved by Newton stays interpreted, and the summary says why."""
    path = os.path.join(ROOT, "diagrams", "examples", "algebraic_loop.yaml")
    d = blocksim.load(path)
    res = blocksim.simulate(d, backend="python", t_final=0.5)
    assert res.stats["backend"] == "interpreted"
    assert any("backend python does not apply" in w and "algebraic loop" in w
               for w in res.stats["warnings"])


def test_generated_path_blames_the_right_block(tmp_path):
    """A non-finite value found in generated code names the block and port."""
    f = tmp_path / "nan.yaml"
    f.write_text("""blocksim: 1
blocks:
  r: {type: Ramp, slope: -1}
  g: {type: Gain, K: 1}
  i: {type: Integrator}
  sq: {type: Function, expression: "sqrt(u)"}
connections:
  - r.out -> g.in
  - g.out -> sq.in
  - sq.out -> i.in
""")
    d = blocksim.load(str(f))
    errors = []
    for backend in ("interpreted", "python"):
        with pytest.raises(NonFiniteError) as info:
            blocksim.simulate(d, backend=backend, solver="rk4", dt=1e-3, t_final=2.0)
        errors.append(info.value)
    assert errors[0].block == errors[1].block == "sq"
    assert errors[0].port == errors[1].port
    assert errors[0].time == errors[1].time


def test_check_reports_the_backends(capsys, tmp_path):
    from cli.main import main

    path = os.path.join(ROOT, "diagrams", "two_cart.yaml")
    assert main(["check", path]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "back ends:" in out
    assert "python: generated code; kernels for 4 of 4 called blocks; rk4 loop generated, " \
           "through sample hits and breakpoints" in out
    if HAS_NUMBA:
        assert "switching at its located crossings itself" in out.split("numba:")[1]
        # location off: numba's loop switches at its accepted points, python's hands back
        off = tmp_path / "off.yaml"
        with open(path) as f:
            off.write_text(f.read().replace("simulation:\n", "simulation:\n  zero_crossings: "
                                            "false\n", 1))
        assert main(["check", str(off)]) == 0
        python, numba = " ".join(capsys.readouterr().out.split()).split("numba:")
        assert "switching" not in python.split("python:")[1]
        assert "switching at its accepted points itself (location off)" in numba
    # a block without a python kernel is called through its methods, and said so
    path = os.path.join(ROOT, "diagrams", "examples", "discrete_pi_zoh.yaml")
    assert main(["check", path]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert re.search(r"python: generated code; kernels for \d+ of \d+ called blocks", out)
    assert re.search(r"calls the methods of: \[?[\w., ]*(zoh|hold)", out), out


def test_cli_backend_option(tmp_path):
    from cli.main import main

    path = os.path.join(ROOT, "diagrams", "rohrs.yaml")
    out = tmp_path / "r.csv"
    assert main(["run", path, "--t-final", "0.5", "--backend", "python", "-o", str(out),
                 "--quiet"]) == 0
    assert out.exists()


def test_an_ensemble_says_which_back_end_ran():
    path = os.path.join(ROOT, "diagrams", "rohrs.yaml")
    runs = [{"theta": -2}, {"theta": -1}]
    res = blocksim.simulate_ensemble(path, runs, backend="python", t_final=0.2)
    assert res.stats["backend"] == "python" and res.stats["mode"] == "each run alone"
    assert not res.stats["warnings"]
    res = blocksim.simulate_ensemble(path, runs, t_final=0.2)
    assert res.stats["backend"] == "interpreted" and res.stats["mode"] == "batched"


def test_expression_constants_are_parameters_not_source():
    """Example 6's expressions use the constant theta_hat: another value, the same source."""
    path = os.path.join(ROOT, "diagrams", "nonlinear.yaml")
    texts = []
    for theta_hat in (0.0, 0.37):
        plan = blocksim.compile_diagram(blocksim.load(path, overrides={"theta_hat": theta_hat}))
        src = generate(plan, plan.new_context(0.0), "python", method="rk4")
        assert "controller.cube" not in src.fallbacks and "plant.x" not in src.fallbacks
        assert "0.37" not in src.text and not re.search(r"\bth\b", src.text)
        texts.append(src.text)
    assert texts[0] == texts[1]


def test_a_hostile_expression_never_reaches_the_generator(tmp_path):
    """The loader refuses it (the emitter re-validates what it is given anyway)."""
    f = tmp_path / "evil.yaml"
    f.write_text("""blocksim: 1
blocks:
  r: {type: Step}
  g: {type: Function, expression: "u.__class__"}
connections:
  - r.out -> g.in
""")
    with pytest.raises(blocksim.BlocksimError, match="attribute"):
        blocksim.simulate(blocksim.load(str(f)), backend="python", t_final=1.0)


def test_compile_once_compiles_under_the_lock_and_only_once(tmp_path):
    """The shared loop's compilation is made holding ``numba.lock`` (another process
    asking for it waits, then loads numba's cache), for the types of the call's
    arguments, and only where the dispatcher has none in this process yet."""
    fcntl = pytest.importorskip("fcntl")
    from blocksim.compile.compile_lock import compile_once

    lock = tmp_path / "locks" / "numba.lock"

    class Dispatcher:
        signatures = []

        def typeof_pyval(self, value):
            return type(value).__name__

        def compile(self, signature):
            with open(lock, "a") as other:      # held: another open file cannot take it
                with pytest.raises(BlockingIOError):
                    fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self.signatures.append(signature)

    d = Dispatcher()
    compile_once(d, (1.0, 2, np.zeros(3)), str(tmp_path / "locks"))
    assert d.signatures == [("float", "int", "ndarray")]
    compile_once(d, (1.0, 2, np.zeros(3)), str(tmp_path / "locks"))
    assert len(d.signatures) == 1
    with open(lock, "a") as f:                   # released
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    # a folder where the lock cannot be made (a file in its way): compiled all the same
    blocked = tmp_path / "file"
    blocked.write_text("")
    d.signatures.clear()
    d.compile = lambda signature: d.signatures.append(signature)
    compile_once(d, (1.0,), str(blocked / "locks"))
    assert d.signatures == [("float",)]
