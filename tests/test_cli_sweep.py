"""``blocksim sweep`` and the ensembles on Dask."""

import csv
import io

import numpy as np
import pytest

import blocksim
from blocksim_cli.common import UsageError
from blocksim_cli.sweep import build_runs
from test_cli import PRECIOUS, assert_untouched, cli, no_traceback, precious  # noqa: F401
from test_ensemble import DIAGRAM


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    p = tmp_path_factory.mktemp("sweep") / "ens.yaml"
    p.write_text(DIAGRAM)
    return str(p)


def test_sweep_writes_npz_with_every_run(path, tmp_path):
    out = tmp_path / "s.npz"
    proc = cli("sweep", path, "--vary", "k=0.5:1.5:3", "--vary", "seed=1..2", "--t-final", "1",
               "--no-zero-crossings", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "6 runs (6 ok)" in proc.stdout
    with np.load(out) as z:
        assert z["y"].shape == (6, z["t"].size) and z["t"][-1] == pytest.approx(1.0)
        assert z["param:k"].tolist() == [0.5, 0.5, 1.0, 1.0, 1.5, 1.5]
        assert z["param:seed"].tolist() == [1, 2, 1, 2, 1, 2]
        alone = blocksim.simulate(blocksim.load(path, overrides={"k": 1.0, "seed": 2}),
                                  t_final=1, zero_crossings=False)
        assert np.max(np.abs(z["y"][3] - alone["y"])) <= 1e-12


def test_sweep_csv_random_draws_and_plot(path, tmp_path):
    out, png = tmp_path / "s.csv", tmp_path / "s.png"
    proc = cli("sweep", path, "--vary", "a=uniform(0.2,1)", "--samples", "4", "--seed", "3",
               "--set", "k=2", "--signals", "y,u", "--t-final", "1", "-o", out, "--plot", png)
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert lines[0].split(",")[:2] == ["run", "a"] and len(lines) == 5
    a = [float(r.split(",")[1]) for r in lines[1:]]
    assert a == pytest.approx(list(np.random.default_rng(3).uniform(0.2, 1, 4)))
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_sweep_reports_failed_runs_and_keeps_going(path, tmp_path):
    out = tmp_path / "s.csv"
    proc = cli("sweep", path, "--vary", "k=1,1e155", "--set", "a=1e150", "--t-final", "1",
               "--no-zero-crossings", "-o", out)
    assert proc.returncode == 0
    assert "1 run of 2 failed; run 1 (k = 1e+155)" in proc.stderr
    rows = list(csv.reader(io.StringIO(out.read_text())))
    assert rows[1][-1] == "ok" and rows[2][-1].startswith("failed: ")
    assert "non-finite value" in rows[2][-1]


@pytest.mark.parametrize("args, message", [
    (["--vary", "k"], "NAME=VALUES"),
    (["--vary", "k=1:2"], "start:stop:count"),
    (["--vary", "k=uniform(0,1)"], "--samples"),
    (["--vary", "k=1,2", "--samples", "3"], "random --vary"),
    (["--vary", "k=1", "--vary", "k=2"], "given twice"),
    ([], "at least one --vary"),
    (["--vary", "k=1", "-o", "x.txt"], "unknown output type"),
    (["--vary", "k=1", "--batch-size", "0"], "batch_size"),
])
def test_sweep_usage_errors(path, precious, args, message):  # noqa: F811
    proc = cli("sweep", path, *args)
    assert proc.returncode == 2 and message in proc.stderr
    no_traceback(proc)
    assert_untouched(precious)


def test_sweep_diagram_errors_exit_1(path, precious):  # noqa: F811
    proc = cli("sweep", path, "--vary", "nope=1,2", "-o", precious["csv"])
    assert proc.returncode == 1 and "nope" in proc.stderr
    no_traceback(proc)
    assert_untouched(precious)


def test_build_runs_product_of_grid_and_draws():
    runs = build_runs(["a=1,2", "x=normal(0,1)"], 3, 5)
    assert len(runs) == 6 and [r["a"] for r in runs] == [1, 1, 1, 2, 2, 2]
    assert [r["x"] for r in runs[:3]] == [r["x"] for r in runs[3:]]
    with pytest.raises(UsageError):
        build_runs(["a=1"], 2, 0)


# -- Dask ------------------------------------------------------------------------------
#: The tests on the cluster share one xdist worker: one LocalCluster for all of them.
DASK_GROUP = pytest.mark.xdist_group("dask_cluster")


@pytest.fixture(scope="module")
def scheduler():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                       protocol="tcp", host="127.0.0.1",
                                       dashboard_address=None)
    yield cluster.scheduler_address
    cluster.close()


@DASK_GROUP
def test_dask_scheduler_gives_the_local_result(path, scheduler):
    runs = blocksim.grid(k=[0.5, 1.0, 2.0], seed=[1, 2])
    local = blocksim.simulate_ensemble(path, runs, t_final=1, batch_size=2)
    remote = blocksim.simulate_ensemble(path, runs, t_final=1, batch_size=2,
                                        scheduler=scheduler)
    assert remote.stats["batches"] == 3 and remote.stats["workers"] == 2
    for n in local.signals:
        assert np.array_equal(local[n], remote[n])
    assert remote.errors == local.errors


@DASK_GROUP
def test_sweep_cli_on_a_scheduler(path, tmp_path, scheduler):
    out = tmp_path / "s.npz"
    proc = cli("sweep", path, "--vary", "seed=1..4", "--t-final", "0.5", "--batch-size", "2",
               "--scheduler", scheduler, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "on 2 workers" in proc.stdout
    with np.load(out) as z:
        assert z["y"].shape[0] == 4


def test_missing_dask_is_one_clear_message(path, monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name.startswith("dask"):
            raise ImportError(name)
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(blocksim.OptionError, match=r'pip install "blocksim\[cluster\]"'):
        blocksim.simulate_ensemble(path, [{}], t_final=0.5, workers=2)


def test_progress_bar_counts_runs():
    from blocksim_cli.progress import ProgressBar

    bar = ProgressBar(io.StringIO(), delay=0, unit="runs", clock=lambda: 10.0)
    text = bar.line(48, 100, 5.0)
    assert "48 / 100 runs" in text and " 48%" in text and "t =" not in text


@DASK_GROUP
def test_dask_spreads_the_runs_over_the_workers(path, scheduler):
    runs = blocksim.grid(seed=list(range(1, 9)))
    remote = blocksim.simulate_ensemble(path, runs, t_final=0.5, zero_crossings=False,
                                        scheduler=scheduler)
    assert remote.stats["batches"] == 2           # one per worker
    local = blocksim.simulate_ensemble(path, runs, t_final=0.5, zero_crossings=False,
                                       batch_size=4)
    for n in local.signals:
        assert np.array_equal(local[n], remote[n])


@DASK_GROUP
def test_sweep_each_run_alone_on_a_scheduler(path, tmp_path, scheduler):
    # a generated back end: every run alone, the same on the cluster as here
    out = tmp_path / "s.npz"
    proc = cli("sweep", path, "--vary", "a=0.3,0.6,5", "--t-final", "1", "--backend", "python",
               "--no-zero-crossings", "--scheduler", scheduler, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "3 runs (3 ok) each alone (python back end)" in proc.stdout
    assert "switches in 2 of 3 runs were not located" in proc.stderr
    local = blocksim.simulate_ensemble(path, blocksim.grid(a=[0.3, 0.6, 5.0]), t_final=1,
                                       backend="python", zero_crossings=False)
    with np.load(out) as z:
        assert np.array_equal(z["y"], local["y"])
