"""The paper's three designs as shipped diagrams (``diagrams/*.yaml``), checked.

Quan, Lin, Cai, "Output Feedback Tracking Control for a Class of Uncertain
Systems subject to Unmodeled Dynamics and Delay at Input", with every open
value fixed by ``docs/designs.md``. What is checked:

* all 16 cases (Rohrs x 2 references, nonlinear x 2, two-cart 3 cases x 2
  references x noise on/off) run under rk4, dt = 1e-3, over 60 s, with the
  logged signals named as specified;
* tracking bounds, from the numbers of the hand-written reference
  (``docs/paper_notes.md`` section 6), with the margin of each justified where
  it is asserted; the noisy two-cart cases, which do not track, are asserted
  to be what they are (finite, bounded, saturated, off by a bias);
* blocksim against the monolithic numpy reference ``bench/paper_monolithic.py``
  on the same case (same RK4, same dt, same semantics): round-off, except for
  one documented difference of the delay's first interpolated stage;
* the additive state decomposition identity on the paper's plants;
* halving dt, an adaptive solver, fused against unfused plans;
* the two-cart compensator derived from theta_hat inside the file.

Each of the 16 cases is simulated once at the full horizon and shared between
tests (module-scoped cache), and so is its reference run. Checks whose
horizon proves nothing beyond the first seconds run shorter (:data:`SHORT`,
:data:`FUSED_SHORT`, :data:`STENCIL_SHORT`; each says why where it is set)
and compare with the start of the full run. Under pytest-xdist the tests of
one design share a worker (``xdist_group``), so no case is simulated twice and
numba, where installed, compiles each design's plan once.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import sys

import numpy as np
import pytest
import scipy.signal as sg

import blocksim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DIAGRAMS = os.path.join(ROOT, "diagrams")
BENCH = os.path.join(ROOT, "bench", "paper_monolithic.py")

T_FINAL, DT = 60.0, 1e-3
N = int(round(T_FINAL / DT)) + 1

# Step halving and rk4 against the adaptive solvers: the largest differences over
# [0, 20] are all reached before t = 7 s (rk4's error comes from the saturation
# switching of the start; measured with the corners located: halving max at
# t = 1.26 s (Rohrs sine) and 4.03 s (two-cart c2), rk4 - RK45 at 0.2-6.0 s,
# RK45 - DOP853 at 4.96 s), so each maximum over [0, 10] is the maximum over
# [0, 20]; the one exception is Rohrs step, whose rk4 - RK45 difference is
# RK45's error on the settled loop (4.1e-9 over [0, 10], 4.7e-9 at t = 16 s,
# both well inside its bound). Measured again over [0, 7] and [0, 10]: every one
# of these maxima is the same number over [0, 7] (halving 4.28e-12 at 1.26 s and
# 1.20e-8 at 4.03 s; rk4 - RK45 1.53e-6 at 0.20 s, 6.21e-7 at 4.37 s, 1.95e-7 at
# 6.02 s; two-cart c1 RK45 - DOP853 1.15e-7 at 4.96 s, rk4 - DOP853 4.21e-7 at
# 4.79 s), Rohrs step's settled RK45 error 3.8e-9 there (4.1e-9 over [0, 10]).
# These runs stop at SHORT, and the bounds are the same.
SHORT = 7.0
N_SHORT = int(round(SHORT / DT)) + 1
# Fused against unfused plans: the same arithmetic reordered, so round-off from
# the first step; 2 s covers the saturated start, the delay's first interpolated
# stages (tau = 0.1 s) and 200 noise ticks.
FUSED_SHORT = 2.0
# The delay-stencil explanation: the one stage that differs is at t = tau, and
# the full-horizon agreement is asserted against the unpatched reference.
STENCIL_SHORT = 5.0
# Location off against the reference (the same semantics, so round-off): the
# saturation's switching happens in the first seconds of every noise-free case
# (the last switch at t = 2.2 s; the noisy cases switch throughout) and the delay's
# first stages at tau = 0.1 s. Measured over [0, 10]: every largest difference of
# y, u and d_new that is above round-off (1e-14) is reached before t = 4.4 s, so 5 s
# asserts the same numbers.
UNLOCATED_SHORT = 5.0

THETA = [1.0, 2.0, 0.8, 0.5, 1.3, 0.9]      # two-cart, true
THETA_ALT = [1.0, 1.0, 1.0, 0.9, 1.5, 1.0]  # two-cart, the cases' alternative


# -- the 16 cases -----------------------------------------------------------------
def _cases():
    """case id -> (diagram, variants, reference call (function name, kwargs), a)."""
    out = {}
    for ref in ("step", "sine"):
        sine = ("sine",) if ref == "sine" else ()
        out[f"rohrs-{ref}"] = ("rohrs", sine, ("simulate_rohrs", {"reference": ref}), 1.0)
        out[f"nonlinear-{ref}"] = ("nonlinear", sine,
                                   ("simulate_nonlinear", {"reference": ref}), 2.0)
    for c in (1, 2, 3):
        for ref in ("step", "sine"):
            for noise in (True, False):
                variants = (f"case{c}",) + (("sine",) if ref == "sine" else ()) \
                    + (() if noise else ("noise_free",))
                key = f"two_cart-c{c}-{ref}-{'noise' if noise else 'noise_free'}"
                out[key] = ("two_cart", variants,
                            ("simulate_two_cart", {"case": c, "reference": ref, "noise": noise}),
                            1.0)
    return out


CASES = _cases()


STEP_NOISE_FREE = [f"two_cart-c{c}-step-noise_free" for c in (1, 2, 3)]


def _group(case):
    """xdist group of a case: its design's. The cases of one design share one plan
    structure (their references and variants differ in parameter values only), so
    where numba runs them (see :func:`_backend`) it compiles once; the numba test of
    the same diagram in tests/test_backends.py joins the group, and the three
    noise-free two-cart steps are also compared with each other."""
    return "paper:" + CASES[case][0]


def _backend(case):
    """The back end of a case's full run: numba where it is installed (one
    compilation of a few seconds per design, then 0.05-0.8 s a run against 2-5 s
    on the python back end), else auto. Every back end equals the interpreted one
    (tests/test_backends.py), so the checks below hold for all."""
    from blocksim.compile.backends import numba_available
    return "numba" if numba_available() else "auto"


def cases(ids):
    """``ids`` as parameters, each marked with its xdist group."""
    return [pytest.param(c, id=c, marks=pytest.mark.xdist_group(_group(c))) for c in ids]


IDS = list(CASES)
NOISY = [k for k in IDS if k.endswith("-noise")]
DELAYED = [k for k in IDS if not k.startswith("rohrs")]
ASD_CASES = ["rohrs-step", "rohrs-sine", "nonlinear-step", "nonlinear-sine"]
SIGNALS = {"rohrs": {"r", "y", "u", "d_new", "u_p", "v"},
           "nonlinear": {"r", "y", "u", "d_new", "u_p", "v"},
           "two_cart": {"r", "y", "u", "d_new", "v"}}     # no explicit u_p in the two-cart


def load(case, **kw):
    name, variants, _, _ = CASES[case]
    return blocksim.load(os.path.join(DIAGRAMS, f"{name}.yaml"), variants=list(variants), **kw)


def _import(path, name, source):
    """A module named ``name`` made from ``source`` (a patched copy of ``path``)."""
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    exec(compile(source, path, "exec"), mod.__dict__)   # noqa: S102 - our own bench file
    return mod


# The reference pads the input history of the delay with zeros before t = 0 and
# uses the centred 4-point stencil (-1, 9, 9, -1)/16 at the half step of the
# first step after tau, so that stage reads u(-dt) = 0. blocksim's Delay has
# no history before t0 and uses the one-sided stencil (5, 15, -5, 1)/16 on
# u(0..3 dt) there (the block's documented "one-sided at the ends of the
# history"). The input u = z(t) ramps up from 0 with slope ~ a/2, so the two
# differ at that one stage by ~ a dt / 32 ~ 3e-5, which moves y once by
# ~4e-8 (Example 6) and ~5e-9 (two-cart), decaying afterwards. The "patched"
# reference below makes that one stage one-sided too: everything else is the
# reference's own code.
_STENCIL = ("            ud2 = 0.0 if k < m else (9.0 * (hist[k + 2] + hist[k + 3])\n"
            "                                      - hist[k + 1] - hist[k + 4]) / 16.0")
_ONE_SIDED = ("            ud2 = 0.0 if k < m else (\n"
              "                (5.0 * hist[k + 2] + 15.0 * hist[k + 3] - 5.0 * hist[k + 4]\n"
              "                 + hist[k + 5]) / 16.0 if k == m else\n"
              "                (9.0 * (hist[k + 2] + hist[k + 3]) - hist[k + 1] - hist[k + 4]) / 16.0)")


@pytest.fixture(scope="module")
def reference():
    from helpers import bench_module
    return bench_module("paper_monolithic")


@pytest.fixture(scope="module")
def reference_one_sided():
    with open(BENCH, encoding="utf-8") as f:
        src = f.read()
    if src.count(_STENCIL) != 2:
        pytest.skip("bench/paper_monolithic.py changed: its delay stencil is not where "
                    "this test expects it")
    return _import(BENCH, "paper_monolithic_one_sided", src.replace(_STENCIL, _ONE_SIDED))


@pytest.fixture(scope="module")
def full_reference(reference):
    """``full_reference(case)``: the hand-written reference of a two-cart case over the
    full 60 s: bench/paper_numba.py's jitted loop where numba is installed (the same
    equations, RK4 stages and noise draws as bench/paper_monolithic.py, equal to it to
    1e-10 by tests/test_bench_numba.py; measured 0.1 s a run against 2.4 s, plus one
    compilation of ~3 s or a load from its cache), else the Python reference itself."""
    from blocksim.compile.backends import numba_available
    if numba_available():
        from helpers import bench_module
        fn = bench_module("paper_numba").two_cart
    else:
        fn = reference.simulate_two_cart
    cache = {}

    def get(case):
        if case not in cache:
            cache[case] = fn(t_final=T_FINAL, **CASES[case][2][1])
        return cache[case]
    return get


@pytest.fixture(scope="module")
def run():
    """``run(case)``: the rk4, dt = 1e-3, 60 s result of a case, computed once."""
    cache = {}

    def get(case):
        if case not in cache:
            d = load(case)
            if CASES[case][0] in ("rohrs", "nonlinear"):
                # also log the observer and the decomposition (adds no computation)
                d.name_signal("xhat_new", "controller.obs.xhat")
                d.name_signal("xhat_p", "controller.asd.x_p")
                d.name_signal("xhat_s", "controller.asd.x_s")
            # one row per grid time: located saturation corners add no rows
            cache[case] = blocksim.simulate(d, output_interval=DT, backend=_backend(case))
        return cache[case]
    return get


@pytest.fixture(scope="module")
def run_unlocated():
    """``run_unlocated(case)``: the first UNLOCATED_SHORT s with location off.

    The saturation then clips at every stage, as the hand-written reference does.
    """
    cache = {}

    def get(case):
        if case not in cache:
            cache[case] = blocksim.simulate(load(case), output_interval=DT,
                                            t_final=UNLOCATED_SHORT, zero_crossings=False)
        return cache[case]
    return get


@pytest.fixture(scope="module")
def ref_run(reference):
    cache = {}

    def get(case, module=None, t_final=T_FINAL):
        mod = module or reference
        key = (case, mod.__name__, t_final)
        if key not in cache:
            fn, kw = CASES[case][2]
            cache[key] = getattr(mod, fn)(t_final=t_final, **kw)
        return cache[key]
    return get


def metrics(t, y, r, u, v, a):
    sel = t >= 30.0 - 1e-9
    e = y[sel] - r[sel]
    return {"max_err": float(np.max(np.abs(e))), "rms_err": float(np.sqrt(np.mean(e * e))),
            "mean_err": float(np.mean(e)), "peak_u": float(np.max(np.abs(u))),
            "sat_2nd": float(np.mean(np.abs(v[sel]) > a))}


def case_metrics(res, case):
    return metrics(res.t, res["y"], res["r"], res["u"], res["v"], CASES[case][3])


# =============================================================================
# Every diagram and variant runs
# =============================================================================

@pytest.mark.parametrize("case", cases(IDS))
def test_case_runs_rk4_60s(run, case):
    res = run(case)
    # one step per grid interval, plus one per located saturation corner and at
    # most one more where the plant's input delay replays it (a breakpoint)
    assert res.complete and res.stats["solver"] == "rk4" and len(res.t) == N
    assert N - 1 + len(res.events) <= res.stats["steps"] <= N - 1 + 2 * len(res.events)
    assert len(res.t) == N and res.t[0] == 0.0 and res.t[-1] == pytest.approx(T_FINAL)
    for name in SIGNALS[CASES[case][0]]:
        assert np.all(np.isfinite(res[name])), name


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_logged_signal_names_and_defaults(name):
    d = blocksim.load(os.path.join(DIAGRAMS, f"{name}.yaml"))
    assert set(d.signals) == SIGNALS[name]
    assert d.simulation == {"t_final": 60.0, "solver": "rk4", "dt": 1e-3}
    expected = {"sine"} | ({"case1", "case2", "case3", "noise_free", "physical_matrix"}
                           if name == "two_cart" else {"no_H"} if name == "rohrs" else set())
    assert set(d.variants) == expected
    assert d.parameters["r_bias"] == 0.5 and d.parameters["r_amp"] == 0   # default r = 0.5


@pytest.mark.parametrize("case", IDS)
def test_cli_writes_the_csv(case, tmp_path):
    """``blocksim run FILE --variant ... --solver rk4 --dt 1e-3 -o out.csv`` (short horizon;
    the full horizon of the same diagrams is run by the API tests)."""
    from blocksim_cli.main import main
    name, variants, _, _ = CASES[case]
    out = tmp_path / "out.csv"
    argv = ["run", os.path.join(DIAGRAMS, f"{name}.yaml"), "--solver", "rk4", "--dt", "1e-3",
            "--t-final", "0.02", "--output-interval", "1e-3", "-o", str(out), "-q"]
    for v in variants:
        argv += ["--variant", v]
    assert main(argv) == 0
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert set(rows[0]) == {"t"} | SIGNALS[name] and len(rows[0]) == len(SIGNALS[name]) + 1
    assert len(rows) == 1 + 21


def test_two_cart_default_is_case2_with_noise_and_variants_compose():
    path = os.path.join(DIAGRAMS, "two_cart.yaml")
    default = blocksim.load(path)
    assert default == blocksim.load(path, variants=["case2"])
    assert default.parameters["theta"] == THETA and default.parameters["theta_hat"] == THETA_ALT
    assert default.blocks["plant.eps"].params["power"] == 1.0
    d = blocksim.load(path, variants=["case1", "sine", "noise_free"])
    assert d.parameters["theta_hat"] == THETA and d.parameters["theta"] == THETA
    assert d.blocks["r"].params["amplitude"] == 0.5 and d.blocks["r"].params["bias"] == 0
    assert d.blocks["plant.eps"].params["power"] == 0.0
    d = blocksim.load(path, variants=["case3", "physical_matrix"])
    assert d.parameters["theta"] == THETA_ALT and d.parameters["theta_hat"] == THETA_ALT
    # the physical switch acts on the plant and on the controller's model alike
    A_pl = np.array(d.blocks["plant.cart"].params["A"])
    A_ob = np.array(d.blocks["controller.obs"].params["A"])
    assert A_pl[3, 2] == A_ob[3, 2] == 1.5 / 1.0                        # b1/m2
    assert np.array(default.blocks["plant.cart"].params["A"])[3, 2] == 0.9 / 2.0   # b2/m2


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_plant_and_controller_meet_only_through_u_and_y(name):
    """The uncertainty lives in the plant, the controller sees theta_hat, y and r only."""
    d = blocksim.load(os.path.join(DIAGRAMS, f"{name}.yaml"))
    assert set(d.groups) == {"plant", "controller"}

    def group(block):
        return block.split(".")[0] if "." in block else None

    crossing = set()
    for c in d.connections:
        gs, gd = group(c.src.block), group(c.dst.block)
        if gs != gd:
            crossing.add((gs, gd, str(c.src)))
    plant_y = d.groups["plant"]["outports"]["y"]
    ctrl_u = d.groups["controller"]["outports"]["u"]
    refs = {(None, "controller", "r.out")} | ({(None, "controller", "rd.out")}
                                              if name != "two_cart" else set())
    assert crossing == {("plant", "controller", plant_y), ("controller", "plant", ctrl_u)} | refs
    assert "theta_hat" not in d.groups["plant"]["parameters"]
    assert "theta" not in d.groups["controller"]["parameters"]


# =============================================================================
# Tracking, with margins from the reference's numbers
# =============================================================================

# case -> (bound on max|y - r| over [30, 60], reference value, why the margin)
TRACKING = {
    # Rohrs, r = 0.5: the reference gives 1.7e-7; the rk4 discretization error in y
    # at dt = 1e-3 is 1.7e-6 (step halving), so 1e-5 covers both with a factor 6.
    "rohrs-step": 1e-5,
    # Rohrs, sine: 9.2e-5, a structural error (the s/(0.1s+1) filters lag on the
    # 0.2 rad/s signal), not a numerical one (dt halving moves it < 2e-6): x2.
    "rohrs-sine": 2e-4,
    # Example 6, theta(t), d(t) time-varying: 5.4e-3 / 2.9e-3, structural like the
    # above; x2 (the numerical part is ~2e-6).
    "nonlinear-step": 1e-2,
    "nonlinear-sine": 6e-3,
    # two-cart noise-free, r = 0.5: case 1 still settles on the slow poles of the
    # true plant (1.3e-3 at t = 30): x2.3; cases 2, 3: 8.9e-5, 6.3e-5, and the rk4
    # error is ~6e-5 (dt halving), so 3e-4 covers value + error with margin.
    "two_cart-c1-step-noise_free": 3e-3,
    "two_cart-c2-step-noise_free": 3e-4,
    "two_cart-c3-step-noise_free": 3e-4,
    # two-cart noise-free sine: case 2 1.2e-2, x1.25.
    "two_cart-c2-sine-noise_free": 1.5e-2,
}
# Cases 1 and 3, noise-free sine: with an exact model d_new ~ 0 and the error is the
# phase lag of Q(s): group delay sum 1/(10k) = 0.2283 s, error ~ 0.5*0.2*0.2283.
Q_LAG_ERROR = 0.5 * 0.2 * sum(1.0 / (10 * k) for k in range(1, 6))


@pytest.mark.parametrize("case", cases(list(TRACKING)))
def test_tracking_bound(run, case):
    m = case_metrics(run(case), case)
    assert m["max_err"] < TRACKING[case]
    assert m["sat_2nd"] == 0.0          # the saturation is inactive in the second half


@pytest.mark.parametrize("case", cases(["two_cart-c1-sine-noise_free",
                                        "two_cart-c3-sine-noise_free"]))
def test_two_cart_sine_error_is_the_lag_of_Q(run, case):
    m = case_metrics(run(case), case)
    assert m["max_err"] == pytest.approx(Q_LAG_ERROR, rel=0.02)   # 0.02286 vs 0.02283


@pytest.mark.parametrize("case", cases(IDS))
def test_input_is_bounded_by_a(run, case):
    """u = C(s) sat_a(v), C a unit-DC-gain first-order lag from zero: |u| <= a always."""
    assert np.max(np.abs(run(case)["u"])) <= CASES[case][3]


@pytest.mark.parametrize("case", cases(NOISY))
def test_noisy_two_cart_is_bounded_but_does_not_track(run, full_reference, case):
    """docs/paper_notes.md section 8: with the specified noise, v saturates most of
    the time and y stays well below r. The test asserts what is true, and that it is
    the reference's behaviour, number for number."""
    res = run(case)
    m = case_metrics(res, case)
    assert np.max(np.abs(res["y"])) < 2.0 and np.max(np.abs(res["d_new"])) < 5.0
    assert m["sat_2nd"] > 0.4           # reference: 52-77 % of [30, 60] saturated
    assert m["max_err"] > 0.1           # reference: 0.16-0.71: no tracking
    if "-step-" in case:
        assert m["mean_err"] < -0.15    # reference: -0.41 / -0.20 / -0.39, a bias below r
    ref = full_reference(case)
    mr = metrics(ref["t"], ref["y"], ref["r"], ref["u"], ref["v"], 1.0)
    # blocksim locates the saturation's corners, the reference clips at every stage:
    # that moves these metrics by at most 9.6e-5 relative (measured over the 6 noisy
    # cases; with location off they agree to 1e-6, see test_agrees_with_reference)
    for k in ("max_err", "rms_err", "mean_err", "peak_u"):
        assert m[k] == pytest.approx(mr[k], rel=3e-4, abs=1e-7), k
    # the saturated share may differ by the odd step where |v| ~ a within round-off
    assert abs(m["sat_2nd"] - mr["sat_2nd"]) <= 2.0 / 30000


@pytest.mark.xdist_group(_group(STEP_NOISE_FREE[0]))
def test_two_cart_claims_response_speed(run):
    """The paper: cases 2-3 respond faster than case 1 (noise-free, r = 0.5):
    reference t90 = 10.7 / 8.3 / 8.4 s."""
    t90 = {}
    for c, case in zip((1, 2, 3), STEP_NOISE_FREE):
        res = run(case)
        t90[c] = res.t[np.argmax(res["y"] >= 0.45)]
    assert t90[2] < t90[1] - 1.0 and t90[3] < t90[1] - 1.0


# =============================================================================
# Against the hand-written reference
# =============================================================================

# max |delta| of y, u, d_new against bench/paper_monolithic.py as it is, reached:
#   Rohrs 2.6e-14 (round-off); Example 6 4.2e-8; two-cart <= 7.9e-9 (the delay's
#   first interpolated stage, see _STENCIL above).
AGREE = {"rohrs": 1e-12, "nonlinear": 1e-7, "two_cart": 2e-8}
# ... and against the reference with that one stage made one-sided like blocksim's:
#   Example 6 3.8e-15; two-cart noise-free <= 9e-13, noisy <= 1.1e-11 (round-off
#   through the compensator's high-frequency gain, ~5e7/s in case 1).
AGREE_ONE_SIDED = {"nonlinear": 1e-13, "two_cart": 1e-10}


@pytest.mark.parametrize("case", cases(IDS))
def test_agrees_with_reference(run_unlocated, ref_run, case):
    """With location off, blocksim computes what the reference computes."""
    res, ref = run_unlocated(case), ref_run(case, t_final=UNLOCATED_SHORT)
    assert np.array_equal(res.t, ref["t"]) or np.max(np.abs(res.t - ref["t"])) < 1e-12
    tol = AGREE[CASES[case][0]]
    for k in ("y", "u", "d_new"):
        assert np.max(np.abs(res[k] - ref[k])) < tol, k
    # r is a unit sine of t: a difference of one ulp of t (t <= 20) at most
    assert np.max(np.abs(res["r"] - ref["r"])) < 1e-14


@pytest.mark.parametrize("case", cases(DELAYED))
def test_agrees_with_reference_to_round_off_given_the_delay_stencil(
        run_unlocated, ref_run, reference_one_sided, case):
    res = run_unlocated(case)
    ref = ref_run(case, reference_one_sided, t_final=STENCIL_SHORT)
    n = len(ref["t"])
    assert n == int(round(STENCIL_SHORT / DT)) + 1
    tol = AGREE_ONE_SIDED[CASES[case][0]]
    for k in ("y", "u", "d_new"):
        assert np.max(np.abs(res[k][:n] - ref[k])) < tol, k


# =============================================================================
# Additive state decomposition on the paper's plants
# =============================================================================

@pytest.mark.parametrize("case", cases(ASD_CASES))
def test_asd_identity(run, case):
    """xhat_new = xhat_p + xhat_s (Theorem 3) at every logged point, and y = y_p + y_s
    with y_p = c^T xhat_p + d_new (primary output), y_s = c^T xhat_s."""
    res = run(case)
    xn, xp, xs = res["xhat_new"], res["xhat_p"], res["xhat_s"]
    scale = np.maximum(1.0, np.maximum(np.abs(xn), np.abs(xp)))
    assert np.max(np.abs(xp + xs - xn) / scale) <= 4 * np.finfo(float).eps
    y_p, y_s = xp + res["d_new"], xs
    assert np.max(np.abs(y_p + y_s - res["y"])) < 1e-14
    # the decomposition does its job: the primary output tracks r (Problem 1) and
    # the secondary output is small (Problem 2, u -> u_p) over [30, 60]
    sel = res.t >= 30.0
    bound = ASD_PARTS[case]
    assert np.max(np.abs(y_p[sel] - res["r"][sel])) < bound
    assert np.max(np.abs(y_s[sel])) < bound


# case -> bound on max|y_p - r| and max|y_s| over [30, 60]. Neither part is exact:
# d_new' and u_p' are the filtered derivatives s/(0.1s+1), so e_p = y_p - r obeys
# e_p' = -e_p + (d_new' - filtered d_new') and u lags u_p. Reached: Rohrs step
# 6.2e-9 / 1.6e-7; Rohrs sine 1.3e-3 / 1.25e-3 (the two cancel in y to 9e-5);
# Example 6 step 1.8e-3 / 3.6e-3; sine 1.8e-3 / 2.1e-3. Bounds x2 or more.
ASD_PARTS = {"rohrs-step": 1e-6, "rohrs-sine": 3e-3, "nonlinear-step": 8e-3,
             "nonlinear-sine": 5e-3}


@pytest.mark.parametrize("case", cases(ASD_CASES))
def test_secondary_state_obeys_the_secondary_system(run, case):
    """xhat_s is the secondary system of the decomposition (eq. Dif_Sec_Sys):
    xhat_s' = f(xhat_p + xhat_s) - f(xhat_p) + b (u - u_p), checked by central
    differences of the logged values on [2, 60] (after the saturated start);
    the O(dt^2) difference error bounds the residual (reached 1.6e-7)."""
    res = run(case)
    xp, xs, u, up = res["xhat_p"], res["xhat_s"], res["u"], res["u_p"]
    if case.startswith("rohrs"):
        def f(x):
            return -3.0 * x              # -(3 + theta_hat) x, theta_hat = 0
        b = 2.0
    else:
        def f(x):
            return -x - x ** 3           # -x - (1 + theta_hat) x^3
        b = 1.0
    rhs = f(xp + xs) - f(xp) + b * (u - up)
    ds = (xs[2:] - xs[:-2]) / (2 * DT)
    sel = res.t[1:-1] >= 2.0
    resid = np.abs(ds - rhs[1:-1])[sel]
    assert np.max(resid) < 1e-6


# =============================================================================
# Numerics: step halving, adaptive solver, fused against unfused
# =============================================================================

# case -> bound on max|y(dt) - y(dt/2)| over [0, 60]; the reference's step-halving
# numbers (docs/paper_notes.md section 2) are 1.7e-6 (Rohrs) and 5.9e-5 (two-cart
# c2 noise-free step): the error comes from the few steps where v crosses the
# linear band of sat (no zero-crossing location), so it is first order; x3.
# rk4 keeps its order through the located saturation corners: halving dt moves y
# by 4.3e-12 (Rohrs sine) and 1.2e-8 (two-cart c2) over [0, 10] (before the
# corners were located: 5e-6 and 2e-4, first order at each corner).
HALVING = {"rohrs-sine": 2e-11, "two_cart-c2-step-noise_free": 5e-8}


@pytest.mark.parametrize("case", cases(list(HALVING)))
def test_halving_dt(run, case):
    res = run(case)
    half = blocksim.simulate(load(case), dt=DT / 2, t_final=SHORT, output_interval=DT / 2)
    assert len(half.t) == 2 * (N_SHORT - 1) + 1
    diff = np.max(np.abs(half["y"][::2] - res["y"][:N_SHORT]))
    assert diff < HALVING[case]
    assert diff > 0.0


# case -> bound on max|y_rk4 - y_RK45| on the 0.01 s grid. With the corners
# located, rk4 at dt = 1e-3 is more accurate than RK45 at rtol 1e-8 here (rk4 is
# within 3e-10 (Rohrs) to 4.7e-7 (two-cart) of DOP853 at rtol 1e-10), so the
# bound is RK45's error: reached 4.7e-9 (Rohrs), 1.5e-6 (Example 6 sine), 6.2e-7
# (two-cart c2 noise-free), 1.9e-7 (two-cart c2 with noise: the held noise has
# breakpoints on its ticks, so both solvers integrate the same input).
ADAPTIVE = {"rohrs-step": 2e-8, "nonlinear-sine": 5e-6,
            "two_cart-c2-step-noise_free": 2e-6, "two_cart-c2-step-noise": 1e-6}


@pytest.mark.parametrize("case", cases(list(ADAPTIVE)))
def test_rk4_agrees_with_adaptive(run, case):
    res = run(case)
    ad = blocksim.simulate(load(case), solver="RK45", rtol=1e-8, atol=1e-10,
                           output_interval=0.01, t_final=SHORT)
    n = (N_SHORT - 1) // 10 + 1
    assert ad.complete and len(ad.t) == n
    assert np.max(np.abs(ad.t - res.t[::10][:n])) < 1e-9
    assert np.max(np.abs(ad["y"] - res["y"][::10][:n])) < ADAPTIVE[case]


@pytest.mark.xdist_group(_group(STEP_NOISE_FREE[0]))
def test_adaptive_solvers_agree_so_the_gap_is_the_rk4_error(run):
    """Two-cart case 1, noise-free step had the largest rk4 / RK45 gap of the 16 cases
    (3.0e-4 while the saturation's corners fell inside rk4 steps). With them located,
    RK45 (rtol 1e-8) and DOP853 (rtol 1e-10) agree to 7.7e-8 and rk4 is within
    4.6e-7 of DOP853: the first-order error at the corners is gone."""
    case = "two_cart-c1-step-noise_free"
    d = load(case)
    a = blocksim.simulate(d, solver="RK45", rtol=1e-8, atol=1e-10, output_interval=0.01,
                          t_final=SHORT)
    b = blocksim.simulate(d, solver="DOP853", rtol=1e-10, atol=1e-12, output_interval=0.01,
                          t_final=SHORT)
    n = (N_SHORT - 1) // 10 + 1
    assert len(a.t) == len(b.t) == n
    assert np.max(np.abs(a["y"] - b["y"])) < 1e-6
    assert np.max(np.abs(run(case)["y"][::10][:n] - b["y"])) < 2e-6


@pytest.mark.parametrize("case", cases(["rohrs-step", "nonlinear-sine",
                                        "two_cart-c2-step-noise"]))
def test_fused_and_unfused_plans_agree(run, case):
    """Same y from the fused plan (the cached full run, first FUSED_SHORT s) and the
    unfused one; over 10 s reached 1.4e-15 (Rohrs), 6e-16 (Example 6), 1.6e-12
    (two-cart: round-off through the compensator's gain)."""
    res = run(case)
    un = blocksim.simulate(load(case), fuse=False, t_final=FUSED_SHORT, output_interval=DT)
    n = len(un.t)
    assert n == int(round(FUSED_SHORT / DT)) + 1 and np.array_equal(un.t, res.t[:n])
    assert np.max(np.abs(un["y"] - res["y"][:n])) < 1e-9


# =============================================================================
# The two-cart compensator is derived from theta_hat inside the file
# =============================================================================

def _cart(theta, physical=False):
    m1, m2, k1, k2, b1, b2 = theta
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-k1 / m1, k1 / m1, -b1 / m1, b1 / m1],
                  [k1 / m2, -(k1 + k2) / m2, (b1 if physical else b2) / m2,
                   -(b1 + b2) / m2]], float)
    return A, np.array([0, 0, 1 / m1, 0.0]), np.array([0, 1, 0, 0.0])


def _trim(p, tol=1e-10):
    p = np.asarray(p, float).ravel()
    keep = np.nonzero(np.abs(p) > tol * np.max(np.abs(p)))[0]
    return p[keep[0]:]


def _compensator(theta_hat, physical=False):
    """K(s) = Q(s) C^{-1}(s) G_yu^{-1}(s) computed directly with numpy/scipy."""
    A, b, c = _cart(theta_hat, physical)
    num_g, den_g = sg.ss2tf(A, b[:, None], c[None, :], np.zeros((1, 1)))
    num_g, den_g = _trim(num_g), _trim(den_g)
    q = np.array([1.0])
    for k in range(1, 6):
        q = np.polymul(q, [1 / (10 * k), 1])
    num, den = np.polymul(den_g, [2, 1]), np.polymul(num_g, q)
    return num / den[0], den / den[0], np.roots(num_g)


@pytest.mark.parametrize("variants, overrides, theta_hat, physical", [
    (["case1"], None, THETA, False),
    (["case2"], None, THETA_ALT, False),
    (["case3"], None, THETA_ALT, False),
    (["case1", "physical_matrix"], None, THETA, True),
    (["case2", "physical_matrix"], None, THETA_ALT, True),
    ([], {"theta_hat": [1, 1.5, 0.8, 0.6, 1.2, 1.1]}, [1, 1.5, 0.8, 0.6, 1.2, 1.1], False),
], ids=["case1", "case2", "case3", "case1-physical", "case2-physical", "override"])
def test_compensator_follows_theta_hat(reference, variants, overrides, theta_hat, physical):
    d = blocksim.load(os.path.join(DIAGRAMS, "two_cart.yaml"), variants=variants,
                      overrides=overrides)
    K = d.blocks["controller.K"].params
    num, den = np.array(K["num"]), np.array(K["den"])
    want_num, want_den, zeros = _compensator(theta_hat, physical)
    assert len(num) == 6 and len(den) == 7          # relative degree 1, order 6
    np.testing.assert_allclose(num, want_num, rtol=1e-12)
    np.testing.assert_allclose(den, want_den, rtol=1e-12)
    comp = reference.two_cart_compensator(theta_hat, physical)
    np.testing.assert_allclose(num, comp["num"], rtol=1e-12)
    np.testing.assert_allclose(den, comp["den"], rtol=1e-12)
    # the controller's observer uses A(theta_hat); the plant keeps A(theta)
    A_hat = _cart(theta_hat, physical)[0]
    np.testing.assert_allclose(d.blocks["controller.obs"].params["A"], A_hat, rtol=1e-15)
    assert np.all(np.real(zeros) < 0)               # G_yu minimum phase
    # poles of K: Q's -10..-50 and the zero of G_yu
    np.testing.assert_allclose(np.sort(np.roots(den).real),
                               np.sort(np.r_[-10.0 * np.arange(1, 6), zeros.real]), rtol=1e-6)


def test_compensator_values_and_change_with_theta_hat():
    path = os.path.join(DIAGRAMS, "two_cart.yaml")
    K1 = blocksim.load(path, variants=["case1"]).blocks["controller.K"].params
    K2 = blocksim.load(path, variants=["case2"]).blocks["controller.K"].params
    # docs/paper_notes.md section 5
    np.testing.assert_allclose(K1["num"], [5.333333e7, 1.546667e8, 1.864e8, 1.062667e8,
                                           3.32e7, 5.333333e6], rtol=1e-6)
    np.testing.assert_allclose(K2["den"], [1, 151, 8650, 233500, 2.965e6, 1.474e7, 1.2e7],
                               rtol=1e-12)
    assert K1["num"][-1] / K1["den"][-1] == pytest.approx(0.5)   # 1/G_yu(0), case 1
    assert K2["num"][-1] / K2["den"][-1] == pytest.approx(0.9)   # case 2
    assert not np.allclose(K1["num"], K2["num"]) and not np.allclose(K1["den"], K2["den"])
    # case 3 changes the plant, not the controller
    K3 = blocksim.load(path, variants=["case3"])
    assert K3.blocks["controller.K"].params == K2
    assert K3.blocks["plant.cart"].params["A"] != \
        blocksim.load(path, variants=["case2"]).blocks["plant.cart"].params["A"]


if __name__ == "__main__":   # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


# =============================================================================
# docs/paper.md's Rohrs pole table is what `blocksim linearize` prints
# =============================================================================

PAPER_MD = os.path.join(ROOT, "docs", "paper.md")


def _pole_table():
    """Rows ``(theta, variants, poles, dc gain)`` between the rohrs-poles markers of paper.md."""
    with open(PAPER_MD, encoding="utf-8") as fh:
        text = fh.read()
    begin, end = "<!-- rohrs-poles: begin -->", "<!-- rohrs-poles: end -->"
    assert begin in text and end in text, "the Rohrs pole table lost its markers"
    rows = []
    for line in text.split(begin)[1].split(end)[0].strip().splitlines()[2:]:
        theta, h, poles, dc = [c.strip() for c in line.strip().strip("|").split("|")]
        variants = ("no_H",) if "no_H" in h else ()
        rows.append((theta, variants, [complex(p.replace(" ", "")) for p in poles.split(",")],
                     float(dc)))
    return rows


def _linearize_cli(theta, variants):
    """Poles and DC gain printed by the documented command (in process)."""
    import contextlib
    import io
    import re

    from blocksim_cli.main import main

    argv = ["linearize", os.path.join(DIAGRAMS, "rohrs.yaml"), "--input", "r.out",
            "--output", "plant.y", "--trim", "--set", f"theta={theta}"]
    for v in variants:
        argv += ["--variant", v]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    text = out.getvalue()
    poles = re.search(r"^poles \(\d+\): (.*)$", text, re.MULTILINE).group(1)
    dc = re.search(r"^DC gain: \[(.*)\]$", text, re.MULTILINE).group(1)
    return [complex(p.strip()) for p in poles.split(",")], float(dc)


def _same_to_printed_digits(got, want):
    """Equal to the six significant digits of ``%g`` (half a unit of the 6th digit)."""
    got, want = np.sort_complex(np.asarray(got)), np.sort_complex(np.asarray(want))
    assert got.shape == want.shape
    for g, w in zip(got, want):
        for a, b in ((g.real, w.real), (g.imag, w.imag)):
            assert abs(a - b) <= 5e-6 * max(abs(b), 1e-300) + 1e-12, (got, want)


@pytest.mark.parametrize("row", range(8))
def test_paper_rohrs_pole_table_is_what_the_cli_prints(row):
    rows = _pole_table()
    assert len(rows) == 8
    assert {(t, v) for t, v, _, _ in rows} == {(t, v) for t in ("-2", "-1", "0", "2")
                                               for v in ((), ("no_H",))}
    theta, variants, poles, dc = rows[row]
    got_poles, got_dc = _linearize_cli(theta, variants)
    _same_to_printed_digits(got_poles, poles)
    assert got_dc == dc


def test_paper_rohrs_pole_table_nominal_row_is_the_designed_poles():
    """Independent truth: without H and with theta = theta_hat = 0 the design is exact,
    its poles those it places: -1, -0.5, -3 twice, -10 twice (see the text under the table)."""
    rows = {(t, v): (p, dc) for t, v, p, dc in _pole_table()}
    poles, dc = rows[("0", ("no_H",))]
    _same_to_printed_digits(poles, [-1, -0.5, -3, -3, -10, -10])
    assert dc == 1.0
    d = blocksim.load(os.path.join(DIAGRAMS, "rohrs.yaml"), variants=("no_H",),
                      overrides={"theta": 0})
    lin = blocksim.linearize(d, ["r.out"], ["plant.y"], x=blocksim.trim(d))
    # double poles: an eigenvalue of multiplicity 2 moves by ~sqrt(eps) under rounding
    np.testing.assert_allclose(np.sort(lin.poles().real), [-10, -10, -3, -3, -1, -0.5],
                               rtol=1e-7)
