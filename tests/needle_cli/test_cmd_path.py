"""``needle path optimize``: both methods in one JSON object, and the figure."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from needle_cli.main import main


def test_optimize_json_has_both_methods_and_eq_4_7(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "paths.png"
    assert main(["path", "optimize", "--depth", "0.05", "--step", "0.01", "--json", "--plot", str(png)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    d = json.loads(out[0])
    assert [round(r["depth"], 6) for r in d["thesis_method"]] == [0.01, 0.02, 0.03, 0.04, 0.05]
    assert d["eq_4_7"]["c1"] == 0.01 and d["eq_4_7"]["c2"] == -0.04 and d["eq_4_7"]["k"] == 71.0
    me = d["min_energy"]
    assert me["success"] is True
    assert me["k_bounds"][0] <= me["k"] <= me["k_bounds"][1]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_optimize_table_names_eq_4_7(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["path", "optimize", "--depth", "0.03"]) == 0
    out = capsys.readouterr().out
    assert "Eq 4.7" in out and "Min-energy path" in out


def test_optimize_rejects_a_step_that_does_not_divide(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["path", "optimize", "--depth", "0.24", "--step", "0.07"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
