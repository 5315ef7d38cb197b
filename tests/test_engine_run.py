"""Run-time behaviour: non-finite values, options, results and their export."""

import csv

import numpy as np
import pytest

import blocksim
from blocksim import NonFiniteError, OptionError
from helpers import chain


def nan_at_one():
    d = blocksim.Diagram("nan")
    # NaN parameters are refused: the NaN comes from an expression of a step at t = 1
    d.add("s", "Step", time=1.0)
    d.add("bad", "Function", expression="nan if u > 0.5 else 0")
    d.add("int", "Integrator")
    d.connect("s.out", "bad.in")
    d.connect("bad.out", "int.in")
    d.name_signal("y", "int.out")
    return d


@pytest.mark.parametrize("solver", ["rk4", "RK45"])
def test_nan_is_caught_with_block_port_and_time(solver):
    with pytest.raises(NonFiniteError) as exc:
        blocksim.simulate(nan_at_one(), t_final=3.0, solver=solver, dt=0.01)
    err = exc.value
    assert err.block == "bad" and err.port == "out" and err.time == 1.0
    assert "block 'bad', port 'out': non-finite value nan at t = 1" in str(err)
    res = err.result
    assert not res.complete and res.error == str(err)
    assert res.t[-1] < 1.0 and np.all(np.isfinite(res["y"]))


def test_diverging_state_is_named():
    d = blocksim.Diagram("blowup")
    d.add("c", "Constant", value=1.0)
    d.add("sum", "Sum", signs="++")
    d.add("int", "Integrator", x0=1.0)
    d.add("k", "Gain", K=1e3)
    d.connect("c.out", "sum.in1")
    d.connect("int.out", "k.in")
    d.connect("k.out", "sum.in2")
    d.connect("sum.out", "int.in")
    with pytest.raises(blocksim.SimulationError) as exc:
        blocksim.simulate(d, t_final=10.0, solver="rk4", dt=0.01)
    assert exc.value.block in ("int", "k", "sum")
    assert not exc.value.result.complete


@pytest.mark.parametrize("opts,match", [
    ({"solver": "rk5"}, "unknown solver 'rk5'.*did you mean 'rk4'"),
    ({"solver": "rk4"}, "fixed-step: give dt"),
    ({"solver": "rk4", "dt": 0.0}, "dt must be a finite number > 0"),
    ({"solver": "rk4", "dt": -1.0}, "dt must be a finite number > 0"),
    ({"t_final": -1.0}, r"t_final \(-1.0\) must be > t0"),
    ({"solver": "rk4", "dt": 0.1, "output_interval": 0.15}, "multiple of dt"),
    ({"tfinal": 1.0}, "unknown option 'tfinal'.*did you mean 't_final'"),
])
def test_bad_options(opts, match):
    with pytest.raises(OptionError, match=match):
        blocksim.simulate(chain(1), **opts)


def test_output_interval_adaptive_uses_dense_output():
    res = blocksim.simulate(chain(2), t_final=10.0, solver="RK45", rtol=1e-9, atol=1e-12,
                            output_interval=0.25)
    np.testing.assert_allclose(res.t, np.arange(41) * 0.25, rtol=0, atol=1e-12)
    exact = 1 - np.exp(-res.t) * (1 + res.t)
    assert np.max(np.abs(res["y"] - exact)) < 1e-8


def test_output_interval_fixed_step():
    res = blocksim.simulate(chain(1), t_final=1.0, solver="rk4", dt=0.01, output_interval=0.1)
    np.testing.assert_allclose(res.t, np.linspace(0, 1, 11), atol=1e-12)


def test_progress_callback_sees_the_end():
    seen = []
    blocksim.simulate(chain(1), t_final=10.0, solver="rk4", dt=0.001,
                      progress=lambda t, tf: seen.append((t, tf)))
    assert len(seen) > 10 and seen[-1] == (10.0, 10.0)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))


def test_result_exports(tmp_path):
    d = blocksim.Diagram("vec")
    d.add("v", "Constant", value=[1.0, 2.0])
    d.add("int", "Integrator")
    d.add("s", "Sine")
    d.connect("v.out", "int.in")
    d.name_signal("x", "int.out")
    d.name_signal("w", "s.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.25)
    path = tmp_path / "out.csv"
    res.to_csv(path)
    rows = list(csv.reader(open(path)))
    assert rows[0] == ["t", "x[0]", "x[1]", "w"]
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(table[:, 0], res.t)
    np.testing.assert_allclose(table[:, 1:3], res["x"])
    np.testing.assert_allclose(table[:, 3], res["w"])
    res.to_npz(tmp_path / "out.npz")
    z = np.load(tmp_path / "out.npz")
    np.testing.assert_array_equal(z["signal:x"], res["x"])
    assert list(z["state_names"]) == ["int[0]", "int[1]"]
    assert res.states.shape == (5, 2)
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv", "out.npz"] or \
        sorted(p.name for p in tmp_path.iterdir()) == ["out.csv", "out.npz"]


def test_to_dataframe_when_pandas_is_installed():
    pd = pytest.importorskip("pandas")
    res = blocksim.simulate(chain(1), t_final=1.0, solver="rk4", dt=0.5)
    df = res.to_dataframe()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == ["y"]


def test_failed_csv_write_leaves_no_file(tmp_path):
    res = blocksim.simulate(chain(1), t_final=1.0, solver="rk4", dt=0.5)
    target = tmp_path / "keep.csv"
    target.write_text("precious")
    with pytest.raises(KeyError):
        res.to_csv(target, signals=["nope"])
    assert target.read_text() == "precious"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.csv"]


class _Raising(blocksim.Block):
    """Raises at t >= 1 (test helper, not registered)."""

    def __init__(self, exc):
        self.exc = exc
        super().__init__()

    def setup(self):
        self.declare_ports(inputs={"in": 1}, outputs={"out": 1})

    def output(self, t, x, u, y, work):
        if t >= 1.0:
            raise self.exc
        y[0][:] = u[0]


@pytest.mark.parametrize("exc", [ValueError("boom"), blocksim.ExpressionError("bad math")])
def test_runtime_errors_name_the_block(exc):
    d = blocksim.Diagram("raise")
    d.add("c", "Sine")
    d.add("r", _Raising(exc))
    d.connect("c.out", "r.in")
    with pytest.raises(blocksim.BlocksimError) as info:
        blocksim.simulate(d, t_final=2.0, solver="rk4", dt=0.1)
    assert info.value.block == "r"
    assert ("boom" if isinstance(exc, ValueError) else "bad math") in str(info.value)


def test_a_block_instance_belongs_to_one_diagram():
    import blocksim
    from blocksim.blocks.base import get_block_type

    g = get_block_type("Gain")(K=2.0)
    d1 = blocksim.Diagram("one")
    d1.add("g", g)
    d2 = blocksim.Diagram("two")
    with pytest.raises(blocksim.DiagramError, match=r"already in diagram 'one'.*copy\(\)"):
        d2.add("g", g)
    c = d2.add("g", g.copy())
    assert c is not g and c.params == g.params and c.owner is d2


def test_a_plan_refuses_blocks_configured_again_since_compiling():
    import blocksim

    d = blocksim.Diagram("w")
    d.add("c", "Constant", value=[1.0, 2.0])
    d.add("k", "Gain", K=3.0)
    d.connect("c.out", "k.in")
    plan = blocksim.compile_diagram(d)
    d.blocks["k"].configure({"in": 3}, {"out": 3})        # as another compile would
    with pytest.raises(blocksim.DiagramError, match="configured again"):
        blocksim.simulate(plan, t_final=1.0)


def test_simulate_takes_a_file_path(tmp_path):
    """A path (str or os.PathLike) is loaded as written; anything else is refused."""
    import pathlib

    path = pathlib.Path(__file__).parent.parent / "diagrams" / "rohrs.yaml"
    by_path = blocksim.simulate(path, t_final=0.5)
    by_str = blocksim.simulate(str(path), t_final=0.5)
    loaded = blocksim.simulate(blocksim.load(path), t_final=0.5)
    for res in (by_path, by_str):
        np.testing.assert_array_equal(res.t, loaded.t)
        np.testing.assert_array_equal(res["y"], loaded["y"])
    with pytest.raises(blocksim.DiagramError, match="no such file"):
        blocksim.simulate(tmp_path / "missing.yaml")
    with pytest.raises(TypeError, match="a diagram file, a Diagram or a Plan, not int"):
        blocksim.simulate(3)
