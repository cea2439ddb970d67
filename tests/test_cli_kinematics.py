"""`./pkm ik` and `./pkm fk`: output, JSON keys, exit codes, --deg and --machine."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pkm_controller.cli.main import EXIT_CONFIG, EXIT_INPUT, main
from pkm_controller.kinematics import Geometry
from pkm_controller.machine import dump_machine

REPO = Path(__file__).resolve().parents[1]
MARGIN_KEYS = ("lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a", "m_b")


def run_json(capsys, *argv: str) -> tuple[int, dict]:
    code = main([*argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_ik_json_at_the_isotropic_point(capsys):
    code, out = run_json(capsys, "ik", "0", "0", "0")
    assert code == 0
    assert set(out) == {"x", "y", "beta", "rho1", "rho2", "rho3", "status", "reason", *MARGIN_KEYS,
                        "machine"}
    assert (out["rho1"], out["rho2"], out["rho3"]) == (-1.0, -1.0, -1.8)
    assert out["status"] == "ok" and out["lambda_1"] == out["lambda_2"] == 1.0
    assert out["machine"] == {"name": "paper-default", "L": 1.0, "L1": 1.0, "L2": 1.8,
                              "psi": pytest.approx(math.pi / 4), "center": [0.0, 0.0]}


def test_ik_values_follow_the_spec_formulas(capsys):
    code, out = run_json(capsys, "ik", "0.2", "-0.1", "0.5")
    assert code == 0
    assert out["rho1"] == pytest.approx(0.2 - math.sqrt(1 - 0.01), abs=1e-15)
    assert out["rho2"] == pytest.approx(-0.1 - math.sqrt(1 - 0.04), abs=1e-15)


def test_fk_json_inverts_ik_and_deg_option(capsys):
    code, ik = run_json(capsys, "ik", "0.1", "0.15", "20", "--deg")
    assert code == 0 and ik["beta"] == pytest.approx(math.radians(20), abs=1e-15)  # JSON in rad
    code, fk = run_json(capsys, "fk", repr(ik["rho1"]), repr(ik["rho2"]), repr(ik["rho3"]))
    assert code == 0
    assert (fk["x"], fk["y"]) == (pytest.approx(0.1, abs=1e-12), pytest.approx(0.15, abs=1e-12))
    assert fk["beta"] == pytest.approx(math.radians(20), abs=1e-12)


def test_not_ok_outcomes_exit_1_with_status_and_nulls(capsys):
    code, out = run_json(capsys, "ik", "1.5", "0", "0")
    assert code == 1 and out["status"] == "unreachable" and out["rho1"] is None
    assert all(out[key] is None for key in MARGIN_KEYS)
    code, out = run_json(capsys, "fk", "-3", "-3", "-1.8")
    assert code == 1 and out["status"] == "unreachable" and out["x"] is None
    # A reachable pose whose rho1 lies beyond the default machine's travel (read from the file,
    # so that a regenerated machine keeps this test meaningful).
    from pkm_controller.machine import load_machine

    limits = load_machine(None).joint_limits
    assert limits is not None
    x, y = 0.995, 0.3
    assert x - math.sqrt(1 - y * y) > limits.axes[0].upper
    code, out = run_json(capsys, "ik", repr(x), repr(y), "0")
    assert code == 1 and out["status"] == "out_of_limits" and "rho1" in out["reason"]
    code, out = run_json(capsys, "ik", "nan", "0", "0")
    assert code == 1 and out["status"] == "non_finite"


def test_text_table_lists_every_margin_with_unit_and_limit(capsys):
    assert main(["ik", "0.1", "-0.2", "0.3"]) == 0
    text = capsys.readouterr().out
    for word in ("rho1 =", "rho3 =", "status   ok", "reason", *MARGIN_KEYS, "> 0.2", "in [0.3333, 3]"):
        assert word in text
    assert main(["ik", "0.1", "-0.2", "45", "--deg"]) == 0
    assert "beta = 45 deg" in capsys.readouterr().out


def test_machine_option_and_bad_inputs(capsys, tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(dump_machine(Geometry(L=2.0, L2=2.5, name="big")))
    code, out = run_json(capsys, "ik", "1.5", "0", "0", "--machine", str(path))
    assert code == 0 and out["machine"]["L"] == 2.0 and out["machine"]["name"] == "big"
    assert out["rho1"] == pytest.approx(1.5 - 2.0, abs=1e-15)
    assert main(["ik", "0", "0", "0", "--machine", str(tmp_path / "missing.yaml")]) == EXIT_CONFIG
    assert main(["ik", "zero", "0", "0"]) == EXIT_INPUT
    assert "not a number" in capsys.readouterr().err


def test_pkm_script_end_to_end():
    env = {**os.environ, "PYTHONPATH": f"{REPO / 'src/pkm_controller'}:{os.environ.get('PYTHONPATH', '')}"}
    done = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "fk", "-1", "-1", "-1.8",
                           "--json"], capture_output=True, text=True, env=env, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert (out["x"], out["y"], out["beta"]) == (0.0, 0.0, 0.0)
    done = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "ik", "-1.5", "0", "0"],
                          capture_output=True, text=True, env=env, timeout=60, check=False)
    assert done.returncode == 1 and "unreachable" in done.stdout
