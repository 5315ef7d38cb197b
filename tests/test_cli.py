"""The ``blocksim`` command line: exit codes, outputs, messages.

Most tests call the entry point in this process (:func:`cli`: ``main(argv)``
with stdout and stderr captured), which exercises everything a user's run does
but the interpreter start-up. A few run ``python -m blocksim`` for real
(:func:`cli_process`): the exit status of the process, a traceback-free
stderr through the real entry point, stderr being a pipe or a terminal, a
missing matplotlib.

Fixtures are in ``tests/data/cli/``: ``lag.yaml`` (a valid diagram with a
subsystem, a discrete block and two variants), ``loop.yaml`` (two algebraic
loops), ``nan.yaml`` (a NaN at t = 0.31 s), ``malformed.yaml``. Every
shipped diagram in ``diagrams/`` is checked too.
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "cli")
ROOT = os.path.dirname(HERE)
LAG = os.path.join(DATA, "lag.yaml")
LOOP = os.path.join(DATA, "loop.yaml")
NAN = os.path.join(DATA, "nan.yaml")
MALFORMED = os.path.join(DATA, "malformed.yaml")
SHIPPED = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml")))

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PRECIOUS = b"precious bytes, not to be touched\n"


class Completed:
    """What :func:`cli` returns: like :class:`subprocess.CompletedProcess` (text)."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def cli(*args):
    """Run ``blocksim ARGS`` in this process; return its exit code and output."""
    from blocksim_cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return Completed(code, out.getvalue(), err.getvalue())


def cli_process(*args, cwd=None, env=None, timeout=120):
    """Run ``python -m blocksim ARGS``; return the CompletedProcess (text)."""
    full_env = dict(os.environ)
    full_env.pop("BLOCKSIM_PROGRESS_DELAY", None)
    full_env["MPLBACKEND"] = "Agg"
    if env:
        full_env.update(env)
    return subprocess.run([sys.executable, "-m", "blocksim", *map(str, args)], cwd=cwd,
                          env=full_env, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def no_traceback(proc):
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stdout, proc.stdout


def leftovers(folder):
    """Temporary files left behind in ``folder``."""
    return [n for n in os.listdir(folder) if n.endswith((".part", ".tmp"))]


@pytest.fixture
def precious(tmp_path):
    """Existing output files that a failed run must leave byte-identical."""
    paths = {ext: tmp_path / f"out.{ext}" for ext in ("csv", "npz", "png", "dot", "svg")}
    for p in paths.values():
        p.write_bytes(PRECIOUS)
    return paths


def assert_untouched(paths):
    for p in paths.values():
        assert p.read_bytes() == PRECIOUS, p
    assert leftovers(os.path.dirname(next(iter(paths.values())))) == []


def read_csv(text):
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], np.array(rows[1:], dtype=float)


# =============================================================================
# help and usage
# =============================================================================

@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["graph"], ["blocks"], ["schema"]])
def test_help_of_every_command_has_an_example(command):
    proc = cli(*command, "--help")
    assert proc.returncode == 0, proc.stderr
    assert "example" in proc.stdout
    assert "usage: blocksim" in proc.stdout


def test_no_command_is_a_usage_error():
    proc = cli_process()
    assert proc.returncode == 2
    assert "COMMAND" in proc.stderr
    no_traceback(proc)


def test_version():
    proc = cli_process("--version")
    assert proc.returncode == 0
    assert proc.stdout.startswith("blocksim ")


def test_the_console_script_is_main():
    from importlib.metadata import entry_points

    from blocksim_cli.main import main
    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "blocksim"]
    assert ep.load() is main


# =============================================================================
# run
# =============================================================================

def test_run_writes_csv_and_prints_a_summary(tmp_path):
    out = tmp_path / "out.csv"
    proc = cli("run", LAG, "-o", out)
    assert proc.returncode == 0, proc.stderr
    no_traceback(proc)
    header, table = read_csv(out.read_text())
    assert header == ["t", "r", "y", "g", "u"]  # the order of the signals: section
    assert table[0, 0] == 0.0 and table[-1, 0] == pytest.approx(1.0)
    # g = k/(tau s + 1) stepped at 0.1 s, k = 2, tau = 0.5
    assert table[-1, 3] == pytest.approx(2 * (1 - np.exp(-0.9 / 0.5)), rel=1e-4)
    text = proc.stdout
    assert "6 blocks" in text and "2 states" in text
    assert re.search(r"RK45: \d+ steps", text)
    assert re.search(r"in [0-9.e-]+ s wall", text)
    assert f"wrote {out}" in text
    assert "final values: r = " in text and "g = " in text
    assert leftovers(tmp_path) == []


def test_run_npz(tmp_path):
    out = tmp_path / "out.npz"
    proc = cli("run", LAG, "-o", out, "--signals", "y,u")
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as z:
        assert set(z.files) >= {"t", "signal:y", "signal:u"}
        assert "signal:g" not in z.files
        assert z["t"].shape == z["signal:y"].shape


def test_run_csv_on_stdout_sends_the_summary_to_stderr():
    proc = cli("run", LAG, "-o", "-", "--signals", "y")
    assert proc.returncode == 0, proc.stderr
    header, table = read_csv(proc.stdout)
    assert header == ["t", "y"]
    assert table.shape[1] == 2
    assert "steps" in proc.stderr


def test_run_quiet_prints_nothing(tmp_path):
    proc = cli("run", LAG, "-q", "-o", tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert (tmp_path / "out.csv").exists()


def test_run_options_reach_the_solver(tmp_path):
    out = tmp_path / "out.csv"
    proc = cli("run", LAG, "--t-final", "0.5", "--solver", "rk4", "--dt", "0.01",
               "--output-interval", "0.1", "-o", out, "--signals", "r")
    assert proc.returncode == 0, proc.stderr
    header, table = read_csv(out.read_text())
    assert np.allclose(table[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert "rk4: 50 steps" in proc.stdout


def test_run_variants_and_set_change_the_result(tmp_path):
    def final_g(*extra):
        proc = cli("run", LAG, "-q", "-o", "-", "--signals", "g", *extra)
        assert proc.returncode == 0, proc.stderr
        return read_csv(proc.stdout)[1][-1, 1]

    base = final_g()
    slow = final_g("--variant", "slow")
    both = final_g("--variant", "slow", "--variant", "strong")
    assert slow < base
    assert both == pytest.approx(2 * slow, rel=1e-6)  # strong: gain 4 instead of 2
    # --set comes after the variants, and may be an expression over parameters
    assert final_g("--variant", "strong", "--set", "k=tau*4",
                   "--set", "tau=[0.25][0]*2") == pytest.approx(base, rel=1e-9)


def test_run_signals_groups_and_unnamed_ports(tmp_path):
    out = tmp_path / "out.csv"
    proc = cli("run", LAG, "-o", out, "--signals", "y+r,u", "--signals", "e.out")
    assert proc.returncode == 0, proc.stderr
    header, _ = read_csv(out.read_text())
    assert header == ["t", "y", "r", "u", "e.out"]


def test_plot_writes_a_valid_png(tmp_path):
    png = tmp_path / "out.png"
    proc = cli("run", LAG, "--plot", png, "--signals", "y+r,u,g")
    assert proc.returncode == 0, proc.stderr
    no_traceback(proc)
    data = png.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    import matplotlib.image
    img = matplotlib.image.imread(str(png))
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    assert img.std() > 0.01  # not a blank canvas
    assert "3 panels" in proc.stdout
    assert leftovers(tmp_path) == []


def test_plot_default_panels_and_svg(tmp_path):
    svg = tmp_path / "out.svg"
    proc = cli("run", LAG, "--plot", svg, "-o", tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    assert "t [s]" in text or "t\u00a0[s]" in text or "t [s]" in text.replace("\u00a0", " ")
    assert "3 panels" in proc.stdout  # g; y with its reference r; u


def test_plot_grouping_rule():
    from blocksim_cli.plot import default_panels

    assert default_panels(["y", "u", "r"]) == [["y", "r"], ["u"]]
    assert default_panels(["x", "x_ref", "e"]) == [["x", "x_ref"], ["e"]]
    assert default_panels(["r", "u"]) == [["r"], ["u"]]  # no y: r on its own


# =============================================================================
# error paths: exit code, no traceback, existing outputs untouched
# =============================================================================

ERRORS = [
    # (name, arguments, exit code, text in stderr)
    ("unknown variant", [LAG, "--variant", "nope"], 1, "variant 'nope'"),
    ("unknown --set parameter", [LAG, "--set", "nope=1"], 1, "'nope'"),
    ("unknown solver", [LAG, "--solver", "rk5"], 2, "did you mean 'rk4'"),
    ("dt = 0", [LAG, "--solver", "rk4", "--dt", "0"], 2, "dt"),
    ("dt < 0", [LAG, "--solver", "euler", "--dt", "-0.1"], 2, "dt"),
    ("fixed step without dt", [LAG, "--solver", "heun"], 2, "dt"),
    ("t_final not finite", [LAG, "--t-final", "inf"], 2, "t_final"),
    ("not a number", [LAG, "--t-final", "soon"], 2, "invalid float"),
    ("unknown flag", [LAG, "--frobnicate"], 2, "unrecognized"),
    ("--set without =", [LAG, "--set", "k"], 2, "name=value"),
    ("--set mapping", [LAG, "--set", "k={a: 1}"], 2, "mapping"),
    ("bad --set expression", [LAG, "--set", "k=__import__('os')"], 1, "k"),
    ("unknown signal", [LAG, "--signals", "y,nope"], 1, "'nope'"),
    ("missing file", [os.path.join(DATA, "missing.yaml")], 1, "missing.yaml"),
    ("directory", [DATA], 1, "directory"),
    ("malformed YAML", [MALFORMED], 1, "malformed.yaml:3"),
    ("algebraic loop", [LOOP], 1, "algebraic loop"),
    ("NaN during the run", [NAN], 1, "t = 0.3"),
]


@pytest.mark.parametrize("name,args,code,text", ERRORS, ids=[e[0] for e in ERRORS])
def test_run_errors(name, args, code, text, precious):
    proc = cli("run", *args, "-o", precious["csv"], "--plot", precious["png"])
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert text in proc.stderr
    if "usage:" not in proc.stderr:  # one message, not a dump
        assert proc.stderr.count("\n") <= 4, proc.stderr
    no_traceback(proc)
    assert_untouched(precious)


def test_run_error_names_file_line_block_and_port(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("blocksim: 1\nblocks:\n  r: {type: Step}\n  g: {type: Gain, K: 2}\n"
                   "connections:\n  - r.out -> g.nope\n")
    proc = cli_process("run", bad)     # the real process: exit status 1, one located line
    assert proc.returncode == 1
    assert re.search(r"bad\.yaml:6:\d+: .*'g'.*'nope'", proc.stderr), proc.stderr
    assert proc.stderr.count("\n") == 1
    no_traceback(proc)


def test_simulation_error_writes_no_partial_result(tmp_path):
    out = tmp_path / "new.csv"
    proc = cli("run", NAN, "-o", out)
    assert proc.returncode == 1
    # the NaN is made by src (sqrt of a negative), not by the integrator it feeds
    assert "nan.yaml" in proc.stderr and "block 'src'" in proc.stderr
    assert "no output written" in proc.stderr
    assert not out.exists()
    assert leftovers(tmp_path) == []


def test_bad_output_names_are_refused_before_running(tmp_path, precious):
    proc = cli("run", LAG, "-o", tmp_path / "out.txt")
    assert proc.returncode == 2 and ".csv or .npz" in proc.stderr
    proc = cli("run", LAG, "--plot", precious["csv"])
    assert proc.returncode == 2 and ".png" in proc.stderr
    proc = cli("run", LAG, "-o", tmp_path / "no" / "such" / "dir.csv")
    assert proc.returncode == 1 and "does not exist" in proc.stderr
    assert_untouched(precious)


def test_debug_shows_the_traceback():
    proc = cli("run", os.path.join(DATA, "missing.yaml"), "--debug")
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr


def test_missing_matplotlib_is_a_clear_error(precious):
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from blocksim_cli.main import main\n"
            f"sys.exit(main(['run', {LAG!r}, '-o', {str(precious['csv'])!r}, "
            f"'--plot', {str(precious['png'])!r}]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "matplotlib" in proc.stderr and "pip install" in proc.stderr
    no_traceback(proc)
    assert_untouched(precious)


# -- in-process: failures the fixtures cannot provoke ------------------------------

def run_main(args, capsys):
    from blocksim_cli.main import main
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_internal_error_exit_3_without_traceback(monkeypatch, capsys, precious):
    import blocksim

    def broken(*a, **k):
        raise ZeroDivisionError("oops")
    monkeypatch.setattr(blocksim, "simulate", broken)
    code, out, err = run_main(["run", LAG, "-o", precious["csv"]], capsys)
    assert code == 3
    assert "internal error: ZeroDivisionError: oops" in err and "--debug" in err
    assert "Traceback" not in err
    code, out, err = run_main(["run", LAG, "--debug", "-o", precious["csv"]], capsys)
    assert code == 3 and "Traceback" in err
    assert_untouched(precious)


def test_interrupt_writes_nothing(monkeypatch, capsys, precious):
    import blocksim

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(blocksim, "simulate", interrupted)
    code, out, err = run_main(["run", LAG, "-o", precious["csv"]], capsys)
    assert code == 130 and "interrupted" in err
    assert_untouched(precious)


def test_failing_plot_keeps_the_data_file_too(monkeypatch, capsys, precious):
    from blocksim_cli import plot

    def broken(*a, **k):
        raise RuntimeError("renderer exploded")
    monkeypatch.setattr(plot, "render", broken)
    code, out, err = run_main(["run", LAG, "-o", precious["csv"], "--plot", precious["png"]],
                              capsys)
    assert code == 3
    assert_untouched(precious)  # the CSV had been staged, not renamed


# =============================================================================
# progress bar
# =============================================================================

class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_bar_waits_throttles_and_erases():
    from blocksim_cli.progress import ProgressBar

    stream, clock = io.StringIO(), FakeClock()
    bar = ProgressBar(stream, delay=1.0, interval=0.1, clock=clock)
    clock.now = 0.5
    bar(1.0, 10.0)
    assert stream.getvalue() == ""  # short runs show nothing
    clock.now = 1.2
    bar(4.0, 10.0)
    first = stream.getvalue()
    assert "40%" in first and "t = 4 / 10 s" in first and first.startswith("\r[")
    clock.now = 1.25
    bar(4.5, 10.0)
    assert stream.getvalue() == first  # throttled
    clock.now = 1.5
    bar(10.0, 10.0)
    assert "100%" in stream.getvalue()
    bar.close()
    assert stream.getvalue().endswith("\r\x1b[K")


def test_progress_only_on_a_terminal_and_not_quiet():
    from blocksim_cli.progress import make_progress

    class TTY(io.StringIO):
        def isatty(self):
            return True

    assert make_progress(False, io.StringIO()) is None
    assert make_progress(True, TTY()) is None
    assert make_progress(False, TTY()) is not None


def test_no_progress_output_when_stderr_is_a_pipe():
    # the run of test_progress_bar_on_a_terminal, which draws the bar there (rk4 needs
    # no scipy.integrate: half the time of the default RK45 in a new process)
    proc = cli_process("run", LAG, "--solver", "rk4", "--dt", "1e-4",
                       env={"BLOCKSIM_PROGRESS_DELAY": "0"})
    assert proc.returncode == 0
    assert "\r" not in proc.stderr and proc.stderr == ""


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_progress_bar_on_a_terminal():
    import pty

    master, slave = pty.openpty()
    env = dict(os.environ, BLOCKSIM_PROGRESS_DELAY="0", MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "blocksim", "run", LAG, "--solver", "rk4",
                             "--dt", "1e-4"], stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    out = proc.stdout.read().decode()
    proc.wait(timeout=60)
    os.close(master)
    err = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0
    assert "%" in err and "t = " in err and "[" in err
    assert err.endswith("\r\x1b[K")  # erased at the end
    assert "rk4: 10000 steps" in out


# =============================================================================
# check
# =============================================================================

def test_check_valid_diagram():
    proc = cli("check", LAG)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "lag.yaml: valid" in text
    assert "blocks (6):" in text
    for block in ("r", "lag", "e", "plant.H", "plant.G", "zoh"):
        assert re.search(rf"^  {re.escape(block)} ", text, re.M), block
    assert "states: 2" in text
    assert re.search(r"sample times:\n  0\.1 s: zoh", text)
    assert "evaluation order" in text
    assert "variants:" in text and "slow" in text
    assert "parameters: tau = 0.5, k = 2" in text


def test_check_applies_variants_and_set():
    proc = cli("check", LAG, "--variant", "slow", "--set", "k=3")
    assert proc.returncode == 0, proc.stderr
    assert "parameters: tau = 5, k = 3" in proc.stdout
    assert "applied: slow" in proc.stdout


def test_check_prints_every_algebraic_loop():
    proc = cli("check", LOOP)
    assert proc.returncode == 1
    no_traceback(proc)
    assert "2 algebraic loops" in proc.stderr
    assert "k.out -> s.in2 -> s.out -> k.in" in proc.stderr
    assert "k2.out -> s.in3 -> s.out -> k2.in" in proc.stderr


@pytest.mark.parametrize("path,code", [(MALFORMED, 1), (os.path.join(DATA, "nope.yaml"), 1)])
def test_check_invalid(path, code):
    proc = cli("check", path)
    assert proc.returncode == code
    no_traceback(proc)


def test_check_quiet():
    proc = cli("check", LAG, "-q")
    assert proc.returncode == 0 and proc.stdout == ""


# =============================================================================
# graph
# =============================================================================

DOT_EDGE = re.compile(r'^\s*"(?:[^"\\]|\\.)+"\s*->\s*"(?:[^"\\]|\\.)+"\s*'
                      r'\[label="(?:[^"\\]|\\.)*"\];$')
DOT_NODE = re.compile(r'^\s*"(?:[^"\\]|\\.)+"\s*\[label="(?:[^"\\]|\\.)*"\];$')
MMD_EDGE = re.compile(r'^\s*[A-Za-z_]\w*\s*-->\|"[^"]*"\|\s*[A-Za-z_]\w*$')
MMD_NODE = re.compile(r'^\s*[A-Za-z_]\w*\["[^"]*"\]$')


def _unquoted(text):
    return re.sub(r'"(?:[^"\\]|\\.)*"', '""', text)


def check_dot(text, blocks, n_edges):
    """Structural check of DOT text (pydot is not a dependency)."""
    lines = text.strip().splitlines()
    assert re.match(r'^digraph "[^"]*" \{$', lines[0])
    assert lines[-1] == "}"
    bare = _unquoted(text)
    assert bare.count("{") == bare.count("}")
    edges = [ln for ln in lines if "->" in _unquoted(ln)]
    assert len(edges) == n_edges
    for ln in edges:
        assert DOT_EDGE.match(ln), ln
    nodes = [ln for ln in lines if DOT_NODE.match(ln) and ln not in edges]
    declared = {re.match(r'^\s*"([^"]+)"', ln).group(1) for ln in nodes}
    assert declared == set(blocks)
    for ln in lines[1:-1]:
        s = ln.strip()
        assert (DOT_EDGE.match(ln) or DOT_NODE.match(ln) or s == "}"
                or re.match(r'^subgraph "cluster_[^"]+" \{$', s)
                or re.match(r'^\w+\s*=\s*("[^"]*"|\w+);$', s)
                or re.match(r'^(node|edge) \[.*\];$', s)), ln
    try:
        import pydot
    except ImportError:
        return
    (graph,) = pydot.graph_from_dot_data(text)
    assert len(graph.get_edges()) == n_edges


def check_mermaid(text, n_edges):
    lines = text.strip().splitlines()
    assert re.match(r"^(flowchart|graph) (LR|TB|TD|RL|BT)$", lines[0])
    edges = [ln for ln in lines if "-->" in ln]
    assert len(edges) == n_edges
    for ln in edges:
        assert MMD_EDGE.match(ln), ln
    opened = sum(1 for ln in lines if ln.strip().startswith("subgraph "))
    assert opened == sum(1 for ln in lines if ln.strip() == "end")
    for ln in lines[1:]:
        s = ln.strip()
        assert MMD_EDGE.match(ln) or MMD_NODE.match(ln) or s == "end" or \
            re.match(r'^subgraph \w+\["[^"]*"\]$', s), ln


LAG_BLOCKS = ["r", "lag", "e", "plant.H", "plant.G", "zoh"]


def test_graph_dot(tmp_path):
    out = tmp_path / "lag.dot"
    proc = cli("graph", LAG, "-o", out)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    check_dot(text, LAG_BLOCKS, 6)
    assert 'subgraph "cluster_plant"' in text
    cluster = text[text.index('subgraph "cluster_plant"'):]
    cluster = cluster[:cluster.index("}")]
    assert '"plant.H"' in cluster and '"plant.G"' in cluster and '"zoh"' not in cluster
    assert '"e" -> "plant.H" [label="out -> in"];' in text
    assert '"plant.G" -> "e" [label="y: out -> in2"];' in text


def test_graph_dot_on_stdout_and_with_a_loop():
    proc = cli("graph", LOOP)
    assert proc.returncode == 0, proc.stderr
    check_dot(proc.stdout, ["r", "s", "k", "k2"], 5)


def test_graph_mermaid(tmp_path):
    out = tmp_path / "lag.mmd"
    proc = cli("graph", LAG, "-o", out)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    check_mermaid(text, 6)
    assert 'subgraph sub_plant["plant"]' in text
    assert 'plant_G -->|"y: out -> in2"| e' in text


def test_graph_image_without_dot_names_the_program(tmp_path, precious, monkeypatch):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    proc = cli("graph", LAG, "-o", precious["svg"])
    assert proc.returncode == 1
    assert "'dot'" in proc.stderr and "Graphviz" in proc.stderr
    no_traceback(proc)
    assert_untouched(precious)


@pytest.mark.skipif(sys.platform == "win32", reason="shell script stand-in for dot")
def test_graph_image_through_dot(tmp_path, monkeypatch):
    """With a stand-in ``dot`` on PATH: DOT goes in on stdin, the image is renamed into place."""
    fake = tmp_path / "bin"
    fake.mkdir()
    script = fake / "dot"
    script.write_text("#!/bin/sh\n# usage: dot -Tsvg -o OUT\n"
                      "out=$3\ncat > \"$out.in\"\n"
                      "printf '<svg xmlns=\"http://www.w3.org/2000/svg\"/>\\n' > \"$out\"\n")
    script.chmod(0o755)
    out = tmp_path / "lag.svg"
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    proc = cli("graph", LAG, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().startswith("<svg")
    fed = [p for p in os.listdir(tmp_path) if p.endswith(".in")]
    assert len(fed) == 1
    check_dot((tmp_path / fed[0]).read_text(), LAG_BLOCKS, 6)


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz is not installed")
def test_graph_png_with_real_dot(tmp_path):
    out = tmp_path / "lag.png"
    proc = cli("graph", LAG, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == PNG_SIGNATURE


def test_graph_errors(tmp_path, precious):
    proc = cli("graph", LAG, "-o", tmp_path / "x.txt")
    assert proc.returncode == 2 and ".mmd" in proc.stderr
    proc = cli("graph", MALFORMED, "-o", precious["dot"])
    assert proc.returncode == 1
    no_traceback(proc)
    assert_untouched(precious)


# =============================================================================
# blocks and schema
# =============================================================================

def test_blocks_catalogue_lists_every_type():
    import blocksim

    proc = cli("blocks")
    assert proc.returncode == 0, proc.stderr
    for name, cls in blocksim.block_types().items():
        assert re.search(rf"^{name} - ", proc.stdout, re.M), name
        for p in cls.parameters:
            assert f" {p.name} (" in proc.stdout
    assert "ports   in: in; out: out" in proc.stdout
    assert "den (required)" in proc.stdout and "time (default 1.0)" in proc.stdout


def test_blocks_names_and_markdown():
    import blocksim

    proc = cli("blocks", "--names")
    assert proc.stdout.split() == list(blocksim.block_types())
    proc = cli("blocks", "--markdown")
    assert proc.returncode == 0 and proc.stdout.startswith("# ")


def test_blocks_one_type_shows_the_full_docstring():
    import inspect

    import blocksim

    proc = cli("blocks", "transferfunction")
    assert proc.returncode == 0
    doc = inspect.cleandoc(blocksim.block_types()["TransferFunction"].__doc__)
    assert doc in proc.stdout
    assert proc.stdout.startswith("TransferFunction\n")


def test_blocks_unknown_type_suggests():
    proc = cli("blocks", "Gian")
    assert proc.returncode == 2
    assert "did you mean 'Gain'" in proc.stderr
    no_traceback(proc)


def test_schema_is_json():
    proc = cli("schema")
    no_traceback(proc)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert isinstance(doc, dict) and ("$schema" in doc or "properties" in doc)


def test_set_values():
    from blocksim_cli.common import UsageError, parse_sets

    got = parse_sets(["a=1", "b=2.5e-3", "c=[1, 2]", "d=[1, 2*tau]", "e=2*pi", "f=true",
                      "g=yes", "h = 3", "i=[[1, 0], [0, 1]]", "j=[1e-3, .inf]", "k=[on]",
                      "m='2*k'", "n=[1, 2"])
    # read by the loader's YAML rules (1.2 core schema: 1e-3 is a number, on a string)
    assert got == {"a": 1, "b": 2.5e-3, "c": [1, 2], "d": "[1, 2*tau]", "e": "2*pi",
                   "f": True, "g": "yes", "h": 3, "i": [[1, 0], [0, 1]],
                   "j": [1e-3, float("inf")], "k": "[on]", "m": "2*k", "n": "[1, 2"}
    for bad in ("k", "=1", "k=", "k={a: 1}"):
        with pytest.raises(UsageError):
            parse_sets([bad])


# =============================================================================
# the shipped diagrams
# =============================================================================

@pytest.mark.parametrize("path", SHIPPED, ids=[os.path.basename(p) for p in SHIPPED])
def test_shipped_diagram_every_command(path, tmp_path):
    proc = cli("check", path)
    assert proc.returncode == 0, proc.stderr
    proc = cli("graph", path, "-o", tmp_path / "d.mmd")
    assert proc.returncode == 0, proc.stderr
    proc = cli("graph", path)
    assert proc.returncode == 0, proc.stderr
    proc = cli("run", path, "--t-final", "0.05", "-o", tmp_path / "out.csv",
               "--plot", tmp_path / "out.png")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out.png").read_bytes()[:8] == PNG_SIGNATURE
