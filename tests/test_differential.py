"""Differential tests: random linear diagrams against an independent solution.

Hypothesis draws diagrams of linear blocks (Gain, Sum, TransferFunction,
StateSpace, Integrator) wired as a random DAG from a constant source, with
feedback edges into Sums from blocks without direct feedthrough (so there is
no algebraic loop). The test assembles the closed-loop state-space model of
the whole diagram itself, with plain numpy from each block's textbook
matrices (not the compiler's code), solves it exactly with ``scipy.linalg.expm``
on the augmented system, and compares every block output with blocksim's
simulation, fused and unfused. The discrete counterpart compares a random
chain of discrete blocks with an exact recursion.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import blocksim

FINITE = dict(allow_nan=False, allow_infinity=False)
coef = st.floats(-2.0, 2.0, **FINITE).map(lambda v: round(v, 3))
pole = st.floats(0.2, 3.0, **FINITE).map(lambda v: round(v, 3))


@st.composite
def linear_diagrams(draw):
    """A list of block specs and wires; see the module docstring."""
    n = draw(st.integers(2, 6))
    specs = []
    for k in range(n):
        kind = draw(st.sampled_from(["Gain", "Sum", "TF1", "TF2", "SS", "Integrator"]))
        srcs = draw(st.lists(st.integers(-1, k - 1), min_size=2 if kind == "Sum" else 1,
                             max_size=2 if kind == "Sum" else 1))
        spec = {"kind": kind, "srcs": srcs}
        if kind == "Gain":
            spec["k"] = draw(coef)
        elif kind == "Sum":
            spec["signs"] = [draw(st.sampled_from([1.0, -1.0])) for _ in srcs]
        elif kind == "TF1":   # b / (s + a): strictly proper
            spec["num"], spec["den"] = [draw(coef)], [1.0, draw(pole)]
        elif kind == "TF2":   # (b1 s + b0) / (s^2 + a1 s + a0): strictly proper
            spec["num"] = [draw(coef), draw(coef)]
            spec["den"] = [1.0, draw(pole), draw(pole)]
        elif kind == "SS":
            spec["A"] = [[-draw(pole), draw(coef)], [draw(coef), -draw(pole)]]
            spec["B"] = [[draw(coef)], [draw(coef)]]
            spec["C"] = [[draw(coef), draw(coef)]]
            spec["D"] = [[draw(st.sampled_from([0.0, draw(coef)]))]]
        else:
            spec["x0"] = draw(coef)
        specs.append(spec)
    # feedback: a Sum's input taken from a later block without feedthrough
    for k, spec in enumerate(specs):
        later = [j for j in range(k + 1, n) if _strictly_proper(specs[j])]
        if spec["kind"] == "Sum" and later and draw(st.booleans()):
            spec["srcs"][1] = draw(st.sampled_from(later))
    return specs


def _strictly_proper(spec):
    return spec["kind"] in ("TF1", "TF2", "Integrator") or (
        spec["kind"] == "SS" and spec["D"][0][0] == 0.0)


def block_matrices(spec):
    """Textbook (A, B, C, D, x0) of one SISO block, independent of blocksim."""
    kind = spec["kind"]
    if kind == "Gain":
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[spec["k"]]]), []
    if kind == "Sum":
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1), []
    if kind == "Integrator":
        return np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), [spec["x0"]]
    if kind == "SS":
        return (np.array(spec["A"]), np.array(spec["B"]), np.array(spec["C"]),
                np.array(spec["D"]), [0.0, 0.0])
    # controllable canonical form of num/den (den monic, strictly proper)
    den = np.array(spec["den"], dtype=float)
    num = np.array(spec["num"], dtype=float)
    m = den.size - 1
    A = np.zeros((m, m))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(m - 1)
    B = np.zeros((m, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, m))
    C[0, m - num.size:] = num
    return A, B, C, np.zeros((1, 1)), [0.0] * m


def closed_loop(specs):
    """(A, B, C, D, x0) of the whole diagram from the source r to every block output."""
    mats = [block_matrices(s) for s in specs]
    n = len(specs)
    sizes = [m[0].shape[0] for m in mats]
    off = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    N = int(off[-1])
    Ab, Bb, Cb = np.zeros((N, N)), np.zeros((N, n)), np.zeros((n, N))
    Db = np.zeros((n, n))
    for k, (A, B, C, D, _) in enumerate(mats):
        s = slice(off[k], off[k + 1])
        Ab[s, s], Bb[s, k], Cb[k, s], Db[k, k] = A, B[:, 0], C[0], D[0, 0]
    # u = G y + H r (one scalar input per block; a Sum's is the signed sum)
    G, H = np.zeros((n, n)), np.zeros((n, 1))
    for k, spec in enumerate(specs):
        weights = spec.get("signs", [1.0] * len(spec["srcs"]))
        for src, w in zip(spec["srcs"], weights):
            if src < 0:
                H[k, 0] += w
            else:
                G[k, src] += w
    M = np.linalg.inv(np.eye(n) - Db @ G)       # y = M (Cb x + Db H r)
    A = Ab + Bb @ G @ M @ Cb
    B = Bb @ G @ M @ Db @ H + Bb @ H
    C = M @ Cb
    D = M @ Db @ H
    x0 = np.concatenate([m[4] for m in mats]) if N else np.zeros(0)
    return A, B, C, D, np.asarray(x0, dtype=float)


def exact_outputs(specs, times):
    """Every block output at ``times`` for r = 1 from t = 0, by expm of the augmented system."""
    A, B, C, D, x0 = closed_loop(specs)
    N = A.shape[0]
    aug = np.zeros((N + 1, N + 1))
    aug[:N, :N], aug[:N, N:] = A, B
    z0 = np.concatenate([x0, [1.0]])
    out = []
    for t in times:
        z = scipy.linalg.expm(aug * t) @ z0
        out.append(C @ z[:N] + D[:, 0])
    return np.array(out)


def build(specs):
    d = blocksim.Diagram("random")
    d.add("r", "Constant", value=1.0)
    for k, spec in enumerate(specs):
        name, kind = f"b{k}", spec["kind"]
        if kind == "Gain":
            d.add(name, "Gain", K=spec["k"])
        elif kind == "Sum":
            d.add(name, "Sum", signs=spec["signs"])
        elif kind in ("TF1", "TF2"):
            d.add(name, "TransferFunction", num=spec["num"], den=spec["den"])
        elif kind == "SS":
            d.add(name, "StateSpace", A=spec["A"], B=spec["B"], C=spec["C"], D=spec["D"])
        else:
            d.add(name, "Integrator", x0=spec["x0"])
    for k, spec in enumerate(specs):
        for i, src in enumerate(spec["srcs"]):
            port = f"in{i + 1}" if spec["kind"] == "Sum" else "in"
            d.connect("r.out" if src < 0 else f"b{src}.out", f"b{k}.{port}")
        d.name_signal(f"y{k}", f"b{k}.out")
    return d


@settings(max_examples=5, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(linear_diagrams(), st.booleans())
def test_random_linear_diagram_matches_expm(specs, fuse):
    times = np.linspace(0.0, 2.0, 9)
    want = exact_outputs(specs, times)
    res = blocksim.simulate(build(specs), t_final=2.0, rtol=1e-9, atol=1e-11,
                            output_times=list(times), fuse=fuse)
    got = np.column_stack([np.ravel(res[f"y{k}"]) for k in range(len(specs))])
    scale = max(1.0, float(np.abs(want).max()))
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * scale)


#: Shrunk counterexamples are kept here as regression cases (none found so far).
REGRESSIONS = [
    [{"kind": "Sum", "srcs": [-1, 1], "signs": [1.0, -1.0]},
     {"kind": "Integrator", "srcs": [0], "x0": 0.5}],
    [{"kind": "TF2", "srcs": [-1], "num": [1.0, 0.5], "den": [1.0, 0.4, 2.0]},
     {"kind": "SS", "srcs": [0], "A": [[-1.0, 0.5], [-0.5, -1.0]], "B": [[1.0], [0.0]],
      "C": [[0.0, 1.0]], "D": [[0.3]]}],
]


@pytest.mark.parametrize("specs", REGRESSIONS)
def test_linear_regressions(specs):
    times = np.linspace(0.0, 2.0, 5)
    want = exact_outputs(specs, times)
    res = blocksim.simulate(build(specs), t_final=2.0, rtol=1e-10, atol=1e-12,
                            output_times=list(times))
    got = np.column_stack([np.ravel(res[f"y{k}"]) for k in range(len(specs))])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


# -- discrete -----------------------------------------------------------------------
@st.composite
def discrete_chains(draw):
    """A chain of discrete SISO blocks (sample time 0.1) fed by a unit step at 0."""
    n = draw(st.integers(1, 4))
    specs = []
    for _ in range(n):
        kind = draw(st.sampled_from(["UnitDelay", "DTF", "Gain"]))
        if kind == "UnitDelay":
            specs.append({"kind": kind, "initial": draw(coef)})
        elif kind == "DTF":   # (b0 + b1 z^-1) / (1 + a1 z^-1)
            specs.append({"kind": kind, "num": [draw(coef), draw(coef)],
                          "den": [1.0, draw(st.floats(-0.9, 0.9, **FINITE).map(
                              lambda v: round(v, 3)))]})
        else:
            specs.append({"kind": kind, "k": draw(coef)})
    return specs


def recursion(specs, steps):
    """Outputs at the sample hits k = 0..steps-1, by the difference equations."""
    u = np.ones(steps)
    outs = []
    for spec in specs:
        y = np.zeros(steps)
        if spec["kind"] == "Gain":
            y = spec["k"] * u
        elif spec["kind"] == "UnitDelay":
            y[0] = spec["initial"]
            y[1:] = u[:-1]
        else:
            (b0, b1), (_, a1) = spec["num"], spec["den"]
            for k in range(steps):
                y[k] = b0 * u[k] + (b1 * u[k - 1] - a1 * y[k - 1] if k else 0.0)
        outs.append(y)
        u = y
    return np.array(outs).T


@settings(max_examples=5, deadline=None, derandomize=True, database=None)
@given(discrete_chains())
def test_random_discrete_chain_matches_the_recursion(specs):
    d = blocksim.Diagram("discrete")
    d.add("r", "Constant", value=1.0)
    prev = "r"
    for k, spec in enumerate(specs):
        name = f"b{k}"
        if spec["kind"] == "UnitDelay":
            d.add(name, "UnitDelay", sample_time=0.1, initial=spec["initial"])
        elif spec["kind"] == "DTF":
            d.add(name, "DiscreteTransferFunction", num=spec["num"], den=spec["den"],
                  sample_time=0.1)
        else:
            d.add(name, "Gain", K=spec["k"])
        d.connect(f"{prev}.out", f"{name}.in")
        d.name_signal(f"y{k}", f"{name}.out")
        prev = name
    steps = 10
    times = [0.1 * k + 0.05 for k in range(steps)]   # between hits: the held values
    res = blocksim.simulate(d, t_final=1.0, output_times=times, solver="rk4", dt=0.05)
    got = np.column_stack([np.ravel(res[f"y{k}"]) for k in range(len(specs))])
    np.testing.assert_allclose(got, recursion(specs, steps), rtol=1e-9, atol=1e-12)
