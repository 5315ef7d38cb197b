"""Hostile and broken diagrams: each class of issue 15 refused cleanly and fast.

Every file of ``tests/data/hostile`` is one class: loading, compiling and
running it must raise the expected :class:`~blocksim.errors.BlocksimError`
subclass with the expected words, a bounded message, and (where the file
says where) ``file:line:column``; no Python warning may escape. Big inputs
(2^21 subsystem instances, an NPZ header claiming 10^12 elements, a FIFO)
are made in ``tmp_path`` at test time. The command line answers each with
exit 1 or 2 and no traceback, and ``check`` and ``run`` agree.
"""

from __future__ import annotations

import os
import signal
import struct
import warnings
import zipfile

import numpy as np
import pytest

import blocksim
import blocksim.limits as limits
from blocksim import errors
from blocksim.budget import check_run
from blocksim.simulate import simulation_options

HERE = os.path.dirname(__file__)
HOSTILE = os.path.join(HERE, "data", "hostile")

#: file -> (error class, words of the message, has a line in the file)
EXPECTED = {
    # internal errors that must be clean ones
    "string_for_count.yaml": ("ParameterError", "parameter 'inputs'", True),
    "string_in_list.yaml": ("ExpressionError", "unknown name 'abc'", True),
    "huge_int_literal.yaml": ("ParameterError", "must be finite", True),
    "huge_hex_literal.yaml": ("ParameterError", "must be finite", True),
    "int_product_overflow.yaml": ("ParameterError", "beyond the range of a float", True),
    "ragged_gain.yaml": ("ParameterError", "not a rectangular array", True),
    "ragged_state_space.yaml": ("ParameterError", "not a rectangular array", True),
    "ragged_observer.yaml": ("ParameterError", "not a rectangular array", True),
    "ragged_asdsplit.yaml": ("ParameterError", "not a rectangular array", True),
    "ragged_selector.yaml": ("ParameterError", "not a rectangular array", True),
    "sum_signs_mapping.yaml": ("ParameterError", "got a mapping", True),
    "sum_signs_strings.yaml": ("ParameterError", "parameter 'signs'", True),
    "nul_subsystem_path.yaml": ("DiagramError", "NUL byte", True),
    "version_list.yaml": ("DiagramError", "format version", True),
    "version_inf.yaml": ("DiagramError", "format version", True),
    "version_string.yaml": ("DiagramError", "format version", True),
    # accepted where an error is due
    "nan_gain.yaml": ("ParameterError", "NaN", True),
    "null_gain.yaml": ("ParameterError", "null", True),
    "overflow_gain.yaml": ("ParameterError", "must be finite", True),
    "saturation_nan.yaml": ("ParameterError", "NaN", True),
    "tiny_dt.yaml": ("LimitError", "max_steps", True),
    "tiny_max_step.yaml": ("LimitError", "max_steps", True),
    "tiny_delay.yaml": ("LimitError", "max_steps", True),
    "tiny_sample_time.yaml": ("LimitError", "max_sample_hits", False),
    "huge_t_final.yaml": ("LimitError", "max_log_bytes", True),
    "huge_t_final_adaptive.yaml": ("LimitError", "settled near", True),
    "huge_t_final_dt_adaptive.yaml": ("LimitError", "settled near", True),
    "pulse_period.yaml": ("LimitError", "max_breakpoints", True),
    "fullwidth_name.yaml": ("ExpressionError", "NFKC", True),
    "script_e.yaml": ("ExpressionError", "NFKC", True),
    # unbounded memory
    "delay_buffer.yaml": ("ParameterError", "parameter 'buffer'", True),
    "wide_function.yaml": ("LimitError", "max_width", True),
    "many_inputs.yaml": ("ParameterError", "must be <= 10000", True),
    "wide_signal.yaml": ("LimitError", "max_total_elements", True),
    "table_dev_zero.yaml": ("ParameterError", "character device", True),
    # messages that leak or flood
    "passwd_subsystem.yaml": ("DiagramError", "not a blocksim diagram file", True),
    "table_passwd.yaml": ("ParameterError", "not a table", True),
    "long_expression.yaml": ("ExpressionError", "unknown name", True),
    "matmul_overflow.yaml": ("NonFiniteError", "block 'g'", False),
    "bad_simulation.yaml": ("OptionError", "give dt", True),
}

#: Longest message accepted (a flood is a bug).
MAX_MESSAGE = 400


def test_every_corpus_file_has_an_expectation():
    files = sorted(f for f in os.listdir(HOSTILE) if f.endswith(".yaml"))
    assert files == sorted(EXPECTED)


def attempt(path, **lim):
    """Load, compile, check the run's budgets and run; return the error raised."""
    with warnings.catch_warnings(), limits.using(**lim):
        warnings.simplefilter("error")
        try:
            d = blocksim.load(path)
            plan = blocksim.compile_diagram(d)
            opts = simulation_options(d)
            check_run(plan, opts)
            blocksim.simulate(plan)
        except errors.BlocksimError as err:
            return err
    raise AssertionError(f"{path} was accepted")


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_hostile_file_is_refused_cleanly(name):
    cls, words, located = EXPECTED[name]
    path = os.path.join(HOSTILE, name)
    err = attempt(path, max_breakpoints=10_000)
    assert type(err).__name__ == cls, str(err)
    text = str(err)
    assert words in text
    assert len(text) <= MAX_MESSAGE, text
    if located:
        assert err.file == path and err.line is not None, text


def test_messages_never_quote_a_file_that_is_not_a_diagram():
    with open("/etc/passwd") as f:
        first = f.readline().strip()
    for name in ("passwd_subsystem.yaml", "table_passwd.yaml"):
        text = str(attempt(os.path.join(HOSTILE, name)))
        assert first[:8] not in text and "root:" not in text


def test_excerpts_are_bounded():
    assert len(errors.excerpt("x" * 10**6)) <= 80
    assert "digits" in errors.excerpt(10**5000)
    err = errors.ParameterError("y" * 50_000)
    assert len(str(err)) <= errors.MAX_LINE


def write(path, text):
    with open(path, "w") as f:
        f.write(text)
    return str(path)


def test_doubling_subsystems_are_refused_before_expanding(tmp_path):
    # 22 files each including the next twice: 2^21 instances, refused at once
    for k in range(22):
        if k == 21:
            body = "blocks:\n  g: {type: Constant}\noutports: {y: g.out}\n"
        else:
            body = (f"blocks:\n  a: {{subsystem: n{k + 1}.yaml}}\n  b: {{subsystem: "
                    f"n{k + 1}.yaml}}\noutports: {{y: a.y}}\n")
        write(tmp_path / f"n{k}.yaml", "blocksim: 1\n" + body)
    with pytest.raises(errors.LimitError) as info:
        blocksim.load(tmp_path / "n0.yaml")
    assert info.value.limit == "max_blocks" and "max_blocks" in str(info.value)
    # the same budget, raised for this load alone, lets a smaller tree through
    d = blocksim.load(tmp_path / "n17.yaml", limits={"max_blocks": 64})
    assert len(d.blocks) == 16


def test_total_parameter_elements_are_budgeted(tmp_path):
    blocks = "".join(f"  c{k}: {{type: Constant, value: \"zeros(1000)\"}}\n" for k in range(10))
    path = write(tmp_path / "many.yaml", "blocksim: 1\nblocks:\n" + blocks)
    with pytest.raises(errors.LimitError) as info:
        blocksim.load(path, limits={"max_total_elements": 5000})
    assert info.value.limit == "max_total_elements" and info.value.line is not None
    assert len(blocksim.load(path).blocks) == 10


def test_diagram_parameters_are_budgeted_as_they_are_made(tmp_path):
    """Many diagram-level parameters, each within the per-value limit, used by no
    block: refused at the one that passes the total, naming it and its line."""
    params = "".join(f"  a{k}: \"zeros(1000)\"\n" for k in range(10))
    sub = write(tmp_path / "sub.yaml", "blocksim: 1\nparameters:\n" + params
                + "blocks:\n  c: {type: Constant, value: 1.0}\n")
    path = write(tmp_path / "top.yaml", "blocksim: 1\nparameters:\n" + params
                 + "blocks:\n  s: {subsystem: sub.yaml}\n")
    with pytest.raises(errors.LimitError) as info:
        blocksim.load(sub, limits={"max_total_elements": 5000})
    assert info.value.limit == "max_total_elements" and info.value.line == 8
    assert "parameter 'a5'" in str(info.value)
    # the scopes of one load count together: 10 + 10 parameters of 1000
    with pytest.raises(errors.LimitError, match="max_total_elements"):
        blocksim.load(path, limits={"max_total_elements": 15000})
    assert blocksim.load(path, limits={"max_total_elements": 25000}).blocks


def test_one_parameter_is_budgeted():
    d = blocksim.Diagram()
    with limits.using(max_param_elements=100):
        with pytest.raises(errors.ParameterError, match="max_param_elements"):
            d.add("c", "Constant", value=np.zeros(101))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = str(tmp_path / "pipe.yaml")
    os.mkfifo(fifo)
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  s: {subsystem: pipe.yaml}\n"
                                       "  t: {type: FromTable, path: pipe.yaml}\n")
    old = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(TimeoutError()))
    signal.alarm(10)
    try:
        with pytest.raises(errors.DiagramError, match="FIFO"):
            blocksim.load(fifo)
        with pytest.raises(errors.DiagramError, match="FIFO") as info:
            blocksim.load(top)
        assert info.value.line == 3
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def npz_with_header(path, shape, payload=b"\0" * 16):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': %r, }" % (shape,)
    header += " " * (63 - (len(header) + 10) % 64) + "\n"
    npy = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + payload
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("t.npy", npy)
        z.writestr("y.npy", npy)


def test_npz_header_is_checked_before_loading(tmp_path):
    npz_with_header(tmp_path / "big.npz", (10**12,))
    path = write(tmp_path / "t.yaml", "blocksim: 1\nblocks:\n  t: {type: FromTable, "
                                      "path: big.npz}\n")
    with pytest.raises(errors.ParameterError, match="declares 1000000000000 elements") as info:
        blocksim.load(path)
    assert info.value.param == "path" and info.value.line == 3
    npz_with_header(tmp_path / "lie.npz", (5,))  # 5 elements declared, 2 given
    path = write(tmp_path / "u.yaml", "blocksim: 1\nblocks:\n  t: {type: FromTable, "
                                      "path: lie.npz}\n")
    with pytest.raises(errors.ParameterError, match="not a valid .npy"):
        blocksim.load(path)


def test_valid_npz_table_still_loads(tmp_path):
    np.savez(tmp_path / "ok.npz", t=np.array([0.0, 1.0]), y=np.array([0.0, 2.0]))
    path = write(tmp_path / "t.yaml", "blocksim: 1\nblocks:\n  t: {type: FromTable, "
                                      "path: ok.npz}\n")
    assert "t" in blocksim.load(path).blocks


def test_api_values_go_through_the_same_checks():
    d = blocksim.Diagram()
    for params in ({"K": "abc"}, {"K": float("nan")}, {"K": [[1, 2], [3]]}, {"K": 10**400},
                   {"K": {"a": 1}}, {"K": None}, {"K": float("inf")}):
        with pytest.raises(errors.ParameterError) as info:
            d.add("g", "Gain", **params)
        assert info.value.param == "K" and info.value.block == "g"
    # infinities are values where a parameter means a limit
    d.add("s", "Saturation", lower=-np.inf, upper=1.0)
    d.add("r", "RateLimiter", rising=np.inf)
    with pytest.raises(errors.ParameterError):
        d.add("i", "Integrator", reset=["a"])


def test_limits_are_overridable_and_checked():
    assert limits.current() == limits.DEFAULTS
    with limits.using(max_steps=5) as lim:
        assert limits.current().max_steps == 5 == lim.max_steps
    assert limits.current().max_steps == limits.DEFAULTS.max_steps
    with pytest.raises(errors.OptionError, match="did you mean 'max_steps'"):
        limits.using(max_stpes=5).__enter__()
    with pytest.raises(errors.OptionError):
        limits.Limits(max_steps=0)
    assert limits.parse_assignment("max_steps=1e8") == ("max_steps", 10**8)
    with pytest.raises(errors.OptionError):
        limits.parse_assignment("max_steps=lots")


def test_simulate_takes_limits():
    d = blocksim.Diagram()
    d.add("c", "Constant")
    d.add("i", "Integrator")
    d.connect("c.out", "i.in")
    with pytest.raises(errors.LimitError, match="max_steps") as info:
        blocksim.simulate(d, solver="euler", dt=0.01, t_final=1.0, limits={"max_steps": 50})
    assert info.value.needed == pytest.approx(100) and info.value.allowed == 50
    res = blocksim.simulate(d, solver="euler", dt=0.01, t_final=1.0, limits={"max_steps": 200})
    assert res.complete


def chained_overflow(names, big, fuse):
    d = blocksim.Diagram()
    d.add("src", "Constant", value=1e200)
    prev = "src"
    for k, (name, kind) in enumerate(names):
        gain = 1e200 if k == big else 1.5
        if kind == "Gain":
            d.add(name, "Gain", K=gain)
        elif kind == "Sum":
            d.add(name, "Sum", signs=[gain])
        else:
            d.add(name, "TransferFunction", num=[gain], den=[1, 1])
        d.connect(f"{prev}.out", f"{name}.in1" if kind == "Sum" else f"{name}.in")
        prev = name
    d.add("i", "Integrator")
    d.connect(f"{prev}.out", "i.in")
    with pytest.raises(errors.SimulationError) as info:
        blocksim.simulate(d, t_final=1.0, fuse=fuse, solver="euler", dt=0.1)
    return info.value.block


@pytest.mark.parametrize("names, big", [
    ([("k", "Gain"), ("f", "Sum"), ("b", "TransferFunction"), ("e", "Gain")], 0),
    ([("e", "TransferFunction"), ("a", "Gain"), ("k", "Sum"), ("b", "Gain")], 2),
    ([("z", "Sum"), ("y", "Gain"), ("a", "TransferFunction")], 1),
])
def test_non_finite_value_blames_the_same_block_fused_or_not(names, big):
    fused = chained_overflow(names, big, True)
    unfused = chained_overflow(names, big, False)
    assert fused == unfused == names[big][0]


# -- the command line ------------------------------------------------------------
def cli(capsys, *argv):
    from blocksim_cli.main import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cli_refuses_with_exit_1_or_2_and_no_traceback(name, capsys, tmp_path):
    path = os.path.join(HOSTILE, name)
    out = tmp_path / "out.csv"
    check, _, check_err = cli(capsys, "check", "-q", path, "--limit", "max_breakpoints=10000")
    run, _, run_err = cli(capsys, "run", "-q", path, "-o", out,
                          "--limit", "max_breakpoints=10000")
    assert run in (1, 2), run_err
    assert "Traceback" not in check_err + run_err and "warning" not in run_err
    assert not out.exists() and os.listdir(tmp_path) == []
    if check != 0:  # a simulation-time error (a NaN) passes check; any other agrees
        assert check == run
        assert check_err.splitlines()[0][:70] == run_err.splitlines()[0][:70]


def test_cli_limit_option(capsys):
    path = os.path.join(HOSTILE, "tiny_sample_time.yaml")
    code, _, err = cli(capsys, "check", path, "--limit", "max_stepz=3")
    assert code == 2 and "did you mean 'max_steps'" in err
    code, _, err = cli(capsys, "check", path, "--limit", "max_steps=-1")
    assert code == 2 and "whole number" in err
    code, _, _ = cli(capsys, "check", "-q", os.path.join(HERE, "..", "diagrams", "rohrs.yaml"),
                     "--limit", "max_blocks=3")
    assert code == 1


def test_a_settled_adaptive_run_is_refused_from_its_forecast():
    # t_final = 1e300 on an oscillator: refused after a few thousand steps,
    # not after max_steps of them
    d = blocksim.load(os.path.join(HOSTILE, "huge_t_final_adaptive.yaml"))
    with pytest.raises(errors.LimitError, match="settled near") as info:
        blocksim.simulate(d)
    assert info.value.limit == "max_steps" and info.value.needed > 1e299
    assert "after 2048 steps" in str(info.value)


@pytest.mark.parametrize("solver, rtol, budget", [("RK45", 1e-6, 3000), ("LSODA", 1e-7, 8000)])
def test_growing_adaptive_steps_are_not_refused(solver, rtol, budget):
    # x' = 20 R x / (1 + t) (R a rotation) is the rotation x = (cos, -sin)(20 ln(1 + t)):
    # its steps grow with t all the way to 1e12, so the forecasts made after 2048
    # steps (which would ask for 1e12 steps at the step of that time) do not refuse it
    d = blocksim.Diagram()
    d.add("p", "NonlinearSystem", f=["20*x[1]/(1+t)", "-20*x[0]/(1+t)"], x0=[1.0, 0.0],
          inputs=0)
    res = blocksim.simulate(d, solver=solver, t_final=1e12, output_interval="steps", rtol=rtol,
                            atol=1e-12, limits={"max_steps": budget})
    assert 2048 < res.stats["steps"] <= budget
    phase = 20 * np.log1p(1e12)
    assert np.allclose(res["p.out"][-1], [np.cos(phase), -np.sin(phase)], atol=1e-3)


def test_steps_are_counted_during_an_adaptive_run():
    # nothing bounds the steps of an adaptive solver in advance: they are counted
    d = blocksim.load(os.path.join(HERE, "..", "diagrams", "examples", "van_der_pol.yaml"))
    with pytest.raises(errors.LimitError, match="more than 50 solver steps") as info:
        blocksim.simulate(d, limits={"max_steps": 50})
    assert info.value.limit == "max_steps"
