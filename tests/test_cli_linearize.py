"""``blocksim linearize`` in-process: report, .npz, figures, one-line errors."""

import os

import numpy as np
import pytest

from blocksim_cli.main import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROHRS = os.path.join(ROOT, "diagrams", "rohrs.yaml")
NONLIN = os.path.join(ROOT, "diagrams", "nonlinear.yaml")


def _loop(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text("""\
blocksim: 1
name: loop
blocks:
  r: {type: Step, time: 0}
  e: {type: Sum, signs: "+-"}
  K: {type: Gain, K: 4}
  G: {type: TransferFunction, num: [1], den: [1, 1, 0]}
connections:
  - r.out -> e.in1
  - G.out -> e.in2
  - e.out -> K.in
  - K.out -> G.in
""")
    return str(path)


def test_report_and_npz(tmp_path, capsys):
    f = _loop(tmp_path)
    out = tmp_path / "m.npz"
    assert main(["linearize", f, "--input", "r.out", "--output", "G.out", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "A: 2 x 2, B: 2 x 1, C: 1 x 2, D: 1 x 1" in text
    # 4 / (s^2 + s + 4): poles -0.5 +- j sqrt(15)/2, DC gain 1
    assert "-0.5-1.93649j, -0.5+1.93649j" in text
    assert "DC gain: [1]" in text and "zeros (0): none" in text
    z = np.load(out)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(z["A"])),
                               [-0.5 - 1.936491673j, -0.5 + 1.936491673j], rtol=1e-9)
    assert list(z["input_names"]) == ["r.out"] and list(z["output_names"]) == ["G.out"]
    assert len(z["state_names"]) == 2


def test_bode_with_margins_and_step(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    f = _loop(tmp_path)
    bode, step = tmp_path / "b.png", tmp_path / "s.png"
    assert main(["linearize", f, "--loop", "K.out", "--bode", str(bode)]) == 0
    text = capsys.readouterr().out
    # L = 4 / (s (s + 1)): |L| = 1 at w^4 + w^2 = 16, phase margin 180 - 90 - atan(w)
    wp = np.sqrt((-1 + np.sqrt(65)) / 2)
    pm = 90 - np.degrees(np.arctan(wp))
    assert f"phase margin {pm:.3g} deg at {wp:.3g} rad/s" in text
    assert "gain margin: infinite" in text
    assert bode.stat().st_size > 1000
    assert main(["linearize", f, "--input", "r.out", "--output", "G.out",
                 "--step", str(step), "--t-final", "10"]) == 0
    text = capsys.readouterr().out
    err = float(text.split("max |nonlinear - linear| = ")[1].split()[0])
    assert err < 1e-6 and step.stat().st_size > 1000


def test_own_margins_agree_with_control(tmp_path):
    pytest.importorskip("control")
    from blocksim.linear_system import LinearSystem, grid_margins
    import control
    L = control.ss(control.tf([10, 10], [0.1, 1, 0, 0]) * control.tf([1], [0.01, 1]))
    lin = LinearSystem(L.A, L.B, L.C, L.D)
    gm, pm, wg, wp = lin.margins()
    gm2, pm2, wg2, wp2 = grid_margins(lin)
    assert pm2 == pytest.approx(pm, rel=1e-6) and wp2 == pytest.approx(wp, rel=1e-6)
    assert gm2 == pytest.approx(gm, rel=1e-5) and wg2 == pytest.approx(wg, rel=1e-5)


def test_rohrs_at_equilibrium(capsys):
    assert main(["linearize", ROHRS, "--input", "r.out", "--output", "plant.y", "--trim"]) == 0
    text = capsys.readouterr().out
    assert "A: 8 x 8" in text and "DC gain: [1]" in text and "unstable" not in text


@pytest.mark.parametrize("argv, message, code", [
    (["--input", "r.out", "--output", "plant.y"], "block 'plant.delay'.*--pade 3", 1),
    (["--input", "r.ot", "--output", "plant.y", "--pade", "2"], "did you mean 'r.out'", 1),
    (["--input", "r.out", "--output", "plant.y", "--at", "x=1"], "--at expects t=VALUE", 2),
    (["--input", "r.out", "--output", "plant.y", "--pade", "0"], "--pade must be", 2),
    (["--input", "r.out", "--input", "rd.out", "--output", "plant.y", "--pade", "2",
      "--bode", "b.png"], "one input and one output", 2),
])
def test_errors_are_one_line(argv, message, code, capsys, tmp_path, monkeypatch):
    import re
    monkeypatch.chdir(tmp_path)
    assert main(["linearize", NONLIN] + argv) == code
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(message, err)
    assert not os.path.exists("b.png")
