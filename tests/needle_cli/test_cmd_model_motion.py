"""``needle model trajectory | wave | energy`` through the real entry point."""

from __future__ import annotations

import json
import math

import pytest
from scipy.integrate import quad

from needle_cli.main import main


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    return json.loads(out[0])


def test_trajectory_at_the_midpoint_of_eq_3_8(capsys: pytest.CaptureFixture[str]) -> None:
    d = _json(capsys, ["model", "trajectory", "--profile", "thesis4", "--qf", "0.05", "0.01", "0.02", "0.03",
                       "--tf", "5", "--t", "2.5", "--json"])
    qf = [0.05, 0.01, 0.02, 0.03]
    # At t = tf/2: q = qf/2, qd = 1.5 qf / tf, qdd = 0.
    assert d["q"] == pytest.approx([v / 2 for v in qf], abs=1e-15)
    assert d["qd"] == pytest.approx([1.5 * v / 5 for v in qf], abs=1e-15)
    assert d["qdd"] == pytest.approx([0.0] * 4, abs=1e-15)


def test_trajectory_table_by_default(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "trajectory", "--qf", "0.05", "0.01", "0.02", "0.03", "--tf", "5", "--t", "5"]) == 0
    out = capsys.readouterr().out
    assert "theta4" in out and "insertion" in out


def test_wave_defaults_are_appendix_a(capsys: pytest.CaptureFixture[str]) -> None:
    d = _json(capsys, ["model", "wave", "--x", "0.05", "0.10", "0.15", "--t", "5", "--json"])
    k, w = 2 * math.pi / 0.15, 2 * math.pi / 32
    for x, y, v in zip((0.05, 0.10, 0.15), d["y"], d["dydt"]):
        assert y == pytest.approx((x + x * x) * math.sin(k * x + w * 5), abs=1e-15)
        assert v == pytest.approx(w * (x + x * x) * math.cos(k * x + w * 5), abs=1e-15)


def test_energy_defaults_to_the_prototype_ei(capsys: pytest.CaptureFixture[str]) -> None:
    c1, c2, k, depth = 0.01, -0.04, 71.0, 0.24
    argv = ["model", "energy", "--c1", str(c1), "--c2", str(c2), "--k", str(k), "--depth", str(depth), "--json"]
    d = _json(capsys, argv)

    def ypp(x: float) -> float:  # Eq 4.6's integrand as printed
        a = c1 * x + c2 * x * x
        return (2 * c2 - k * k * a) * math.sin(k * x) + 2 * k * (c1 + 2 * c2 * x) * math.cos(k * x)

    integral, _ = quad(lambda x: ypp(x) ** 2, 0.0, depth, epsabs=0, epsrel=1e-12, limit=400)
    ei = 70e9 * 0.007 * 0.015**3 / 12
    assert d["energy"] == pytest.approx(ei / 2 * integral, rel=1e-9)
    d2 = _json(capsys, argv + ["--EI", "2"])
    assert d2["energy"] == pytest.approx(integral, rel=1e-9)


@pytest.mark.parametrize(
    "argv",
    [
        ["model", "trajectory", "--qf", "0.05", "0.01", "--tf", "5", "--t", "1"],
        ["model", "trajectory", "--qf", "0.05", "0.01", "0.02", "0.03", "--tf", "5", "--t", "-1"],
        ["model", "trajectory", "--qf", "0.05", "0.01", "0.02", "0.03", "--tf", "0", "--t", "1"],
        ["model", "trajectory", "--profile", "nope", "--qf", "0.05", "--tf", "5", "--t", "1"],
        ["model", "wave", "--x", "nan", "--t", "1"],
        ["model", "energy", "--c1", "1", "--c2", "1", "--k", "40", "--depth", "-0.1"],
        ["model", "energy", "--c1", "1", "--c2", "1", "--k", "40", "--depth", "0.1", "--profile", "nope"],
    ],
)
def test_bad_input_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
