"""``needle model fk|ik|dynamics``: exit codes, one JSON object, one-line errors."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np
import pytest

from needle_cli.main import main
from needle_core.dynamics import DynamicsParams, inertia_matrix
from needle_core.kinematics import forward_kinematics
from needle_core.profiles import load_profile


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse rejects input by raising SystemExit(2)
        code = int(exc.code) if exc.code is not None else 0
    out, err = capsys.readouterr()
    return code, out, err


def _json(out: str) -> dict[str, Any]:
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    obj = json.loads(lines[0])
    assert isinstance(obj, dict)
    return obj


def _one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_fk_json_matches_eq_3_10(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "fk", "--profile", "thesis4", "--q", "0.05", "0.01", "0.02", "0.03", "--json")
    assert code == 0
    obj = _json(out)
    assert set(obj) >= {"tip", "joints"}
    assert set(obj["tip"]) == {"x", "y", "heading"}
    xp = 0.05 + 0.05 * (math.cos(0.06) + math.cos(0.03) + math.cos(0.01) + 1.0)
    yp = 0.05 * (math.sin(0.06) + math.sin(0.03) + math.sin(0.01))
    assert obj["tip"]["x"] == pytest.approx(xp, abs=1e-15)
    assert obj["tip"]["y"] == pytest.approx(yp, abs=1e-15)
    assert obj["tip"]["heading"] == pytest.approx(0.06, abs=1e-15)
    joints = np.array(obj["joints"])
    assert joints.shape == (5, 2)
    np.testing.assert_allclose(joints[0], [0.05, 0.0])
    np.testing.assert_allclose(joints[-1], [xp, yp], atol=1e-15)


def test_fk_table_is_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "fk", "--q", "0", "0", "0", "0")
    assert code == 0
    assert "tip x = 0.2 m" in out
    assert "joint theta3" in out


def test_ik_json_round_trip(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "ik", "--profile", "thesis4", "--target", "0.2", "0.03", "--json")
    assert code == 0
    obj = _json(out)
    assert set(obj) >= {"q", "tip"}
    tip = forward_kinematics(load_profile("thesis4").geometry.lengths_m, obj["q"]).tip
    assert math.hypot(tip.x_m - 0.2, tip.y_m - 0.03) <= 1e-9
    assert obj["tip"]["x"] == pytest.approx(0.2, abs=1e-9)


def test_ik_with_heading(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "ik", "--target", "0.2", "0.03", "--heading", "0.2", "--json")
    assert code == 0
    assert _json(out)["tip"]["heading"] == pytest.approx(0.2, abs=1e-9)


def test_ik_unreachable_exits_1_with_an_error_object(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "ik", "--target", "0.3", "0.0", "--json")
    assert code == 1
    obj = _json(out)
    assert set(obj) == {"error"}
    assert "outside the workspace by 0.05 m" in obj["error"]
    code, out, err = _run(capsys, "model", "ik", "--target", "0.3", "0.0")
    assert code == 1 and out == ""
    assert "outside the workspace" in _one_line_error(err)


def test_ik_coupled_prototype_uses_the_bar_mechanism(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "ik", "--profile", "prototype", "--target", "0.21", "0.0", "--json")
    assert code == 0
    obj = _json(out)
    assert obj["motor_angle_rad"] == pytest.approx(0.0, abs=1e-9)
    assert obj["q"][0] == pytest.approx(0.01, abs=1e-9)
    code, out, _ = _run(capsys, "model", "ik", "--profile", "prototype", "--target", "0.2", "0.0", "--heading", "0.1", "--json")
    assert code == 1 and "heading" in _json(out)["error"]


def test_dynamics_json_keys_and_values(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys, "model", "dynamics", "--profile", "thesis4", "--q", "0", "0.1", "0.2", "0.3", "--qd", "0", "1", "1", "1", "--json"
    )
    assert code == 0
    obj = _json(out)
    assert set(obj) >= {"D", "C", "G", "lengths", "masses", "inertias"}
    d = np.array(obj["D"])
    assert d.shape == (4, 4) and np.array(obj["C"]).shape == (4, 4) and len(obj["G"]) == 4
    np.testing.assert_allclose(d, d.T)
    assert d[0, 0] == pytest.approx(4 * 0.014175, rel=1e-12)  # carrier row carries every link
    np.testing.assert_allclose(obj["masses"], [0.014175] * 4, rtol=1e-12)
    np.testing.assert_allclose(obj["inertias"], [0.014175 * 0.05**2 / 12] * 3, rtol=1e-12)
    np.testing.assert_allclose(obj["lengths"], [0.05] * 4)
    par = DynamicsParams.from_profile(load_profile("thesis4"))
    np.testing.assert_allclose(d, inertia_matrix(par, [0, 0.1, 0.2, 0.3]), rtol=1e-12)
    np.testing.assert_allclose(obj["G"], 0.0)


def test_dynamics_gravity_override(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "dynamics", "--q", "0", "0", "0", "0", "--qd", "0", "0", "0", "0", "--gravity", "9.81", "--json")
    assert code == 0
    g = _json(out)["G"]
    # Straight needle: theta2 holds all three links, m g (L/2 + 3L/2 + 5L/2).
    assert g[1] == pytest.approx(0.014175 * 9.81 * 0.05 * 4.5, rel=1e-12)


def test_dynamics_table_is_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "dynamics", "--q", "0", "0", "0", "0", "--qd", "0", "0", "0", "0")
    assert code == 0
    assert "D(q)" in out and "carrier" in out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (("model", "fk", "--q", "0", "0", "0"), "--q"),
        (("model", "fk", "--q", "0", "nan", "0", "0"), "not finite"),
        (("model", "fk", "--profile", "thesis9", "--q", "0", "0", "0", "0"), "thesis9"),
        (("model", "dynamics", "--q", "0", "0", "0", "0", "--qd", "0", "0"), "--qd"),
        (("model", "dynamics", "--q", "0", "0", "0", "0", "--qd", "0", "0", "0", "0", "--gravity", "-1"), "negative"),
        (("model", "ik", "--target", "0.2"), "--target"),
        (("model", "ik", "--target", "0.2", "inf"), "not finite"),
        (("model",), "required"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], needle: str) -> None:
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert needle in _one_line_error(err)


def test_motion_verbs_are_registered(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "model", "--help")
    assert code == 0
    for verb in ("fk", "ik", "dynamics", "trajectory", "wave", "energy"):
        assert verb in out


def test_model_works_without_the_motion_module(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # None in sys.modules makes the import fail with ModuleNotFoundError for that name.
    monkeypatch.setitem(sys.modules, "needle_cli.cmd_model_motion", None)
    code, out, _ = _run(capsys, "model", "--help")
    assert code == 0
    assert "dynamics" in out and "trajectory" not in out
    code, out, _ = _run(capsys, "model", "fk", "--q", "0", "0", "0", "0", "--json")
    assert code == 0 and _json(out)["tip"]["x"] == pytest.approx(0.2)
