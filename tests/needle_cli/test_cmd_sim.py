"""``needle sim case`` and ``needle sim insert``: table, JSON, plot and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from needle_cli.main import main


def test_case_json_is_one_object_with_the_thesis_inputs(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "case1.png"
    assert main(["sim", "case", "I", "--json", "--plot", str(png)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    d = json.loads(out[0])
    assert d["case"] == "I" and d["angle_unit"] == "deg"
    assert d["cutting_force_n"] == 0.94
    assert d["friction_steps_n"] == [0.5, 0.0, -1.0, -1.5, -1.0, 0.4]
    assert [s["t_s"] for s in d["samples"]] == pytest.approx([0, 2, 4, 6, 8, 10, 12, 14, 16])
    s8 = d["samples"][4]
    # At t = 8 s theta2 = 2 (cos(pi) - 1) deg = -4 deg and theta3 = 2 (1 - cos(2 pi)) = 0.
    assert math.degrees(s8["theta_rad"][0]) == pytest.approx(-4.0, abs=1e-5)
    assert s8["insertion_m"] == pytest.approx(0.024)
    assert d["summary"]["tip_x_travel_m"] == pytest.approx(0.048, abs=1e-6)
    assert "cylindrical joint" in d["thesis_comparison"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_case_table_is_readable_and_names_the_difference(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "case", "III", "--duration", "4"]) == 0
    out = capsys.readouterr().out
    assert "Case III: cutting and friction on all three links" in out
    assert "tip y mm" in out and "stage N" in out
    assert "Compared with the thesis" in out


def test_insert_reports_the_puncture(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "insert", "--depth", "0.02", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # 5 mm to the surface, then the capsule gives at 8 mm (1.5 N on a1 = 100 N/m, a2 = 10937.5 N/m^2).
    assert d["puncture_times_s"]["capsule"] == pytest.approx(0.013 / 0.003, abs=2e-3)
    assert d["peak_axial_force_n"] <= 1.5 + 1e-9


@pytest.mark.parametrize("argv", [["sim", "case", "V"], ["sim", "case", "I", "--duration", "nan"],
                                  ["sim", "insert", "--tissue", "spleen"]])
def test_bad_input_exits_2_with_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        code = main(argv)
        raise SystemExit(code)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
