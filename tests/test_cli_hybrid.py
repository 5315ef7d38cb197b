"""The CLI on hybrid diagrams: events in the summary, warnings, Zeno, the option."""

from __future__ import annotations

from pathlib import Path

import pytest

from blocksim_cli.main import main

EXAMPLES = Path(__file__).resolve().parents[1] / "diagrams" / "examples"


def test_summary_counts_the_events(capsys):
    assert main(["run", str(EXAMPLES / "thermostat.yaml")]) == 0
    out, err = capsys.readouterr()
    assert "events: 18 switches (heater)" in out
    assert err == ""


def test_bouncing_ball_resets_are_counted(capsys, tmp_path):
    csv = tmp_path / "ball.csv"
    assert main(["run", str(EXAMPLES / "bouncing_ball.yaml"), "-o", str(csv),
                 "--output-interval", "0.01"]) == 0
    out, _ = capsys.readouterr()
    assert "events: 7 resets (vel)" in out
    rows = csv.read_text().splitlines()
    assert rows[0] == "t,x,v" and len(rows) == 1 + 1001


def test_location_off_warns_once_even_quiet(capsys):
    assert main(["run", str(EXAMPLES / "thermostat.yaml"), "--no-zero-crossings", "-q"]) == 0
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("blocksim: warning: zero-crossing location "
                                                  "is off: ")
    assert "switches (heater) were not located" in lines[0]


def test_rate_limiter_switches_are_counted_by_kind(capsys):
    # located: the ramps' ends; location off: counted as unlocated switches and warned of
    assert main(["run", str(EXAMPLES / "rate_limiter.yaml")]) == 0
    out, err = capsys.readouterr()
    assert "events: 2 switches (rl)" in out and err == ""
    assert main(["run", str(EXAMPLES / "rate_limiter.yaml"), "--no-zero-crossings"]) == 0
    out, err = capsys.readouterr()
    assert "events: 2 unlocated switches (rl)" in out
    assert "2 switches (rl) were not located" in err and "rate limiter" in err


def test_zeno_fails_cleanly_and_writes_nothing(capsys, tmp_path):
    csv = tmp_path / "ball.csv"
    assert main(["run", str(EXAMPLES / "bouncing_ball.yaml"), "--t-final", "20",
                 "-o", str(csv)]) == 1
    _, err = capsys.readouterr()
    assert "block 'vel': Zeno behaviour" in err and "bouncing_ball.yaml" in err
    assert "Traceback" not in err and "no output written" in err
    assert not csv.exists()


def test_zero_crossings_in_the_file(tmp_path, capsys):
    text = (EXAMPLES / "thermostat.yaml").read_text()
    off = tmp_path / "off.yaml"
    off.write_text(text.replace("simulation: {t_final: 30,",
                                "simulation: {zero_crossings: false, t_final: 30,"))
    assert main(["run", str(off), "-q"]) == 0
    assert "not located" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("simulation: {t_final: 30,",
                                "simulation: {zero_crossings: maybe, t_final: 30,"))
    assert main(["run", str(bad)]) != 0
    err = capsys.readouterr().err
    assert "bad.yaml:" in err and "zero_crossings" in err and "true or false" in err


def test_api_option():
    import blocksim

    d = blocksim.load(EXAMPLES / "thermostat.yaml")
    assert [k for _, _, k in blocksim.simulate(d, zero_crossings=True).events] == ["switch"] * 18
    # off: each switch late by up to a step (RK45's steps reach 30/50 s here), so
    # the cycle drifts and fewer switches fit: what the warning says
    off = blocksim.simulate(d, zero_crossings=False)
    assert 10 <= len(off.events) < 18 and {k for _, _, k in off.events} == {"unlocated"}
    assert off.warnings
    with pytest.raises(blocksim.OptionError, match="zero_crossings"):
        blocksim.simulate(blocksim.load(EXAMPLES / "thermostat.yaml"), zero_crossings="no")
