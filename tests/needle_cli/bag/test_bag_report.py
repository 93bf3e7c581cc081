"""`needle report` on the synthetic fixture bag, whose figures are known in closed
form (tools/make_fixtures.py): targeting error hypot(0.3, 0.4) mm, peak force
hypot(3, 4) N, puncture at 0.8 s, 7 stage steps lost, bending energy 1e-3 t J."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from needle_cli.bag.report import extract, planned_tip_paths, write_report
from needle_cli.main import main as needle

BAG = Path(__file__).resolve().parents[2] / "fixtures" / "bags" / "synthetic_run"
PNG = b"\x89PNG\r\n\x1a\n"


def test_summary_figures_match_the_closed_forms(tmp_path: Path) -> None:
    summary = write_report(BAG, out_dir=tmp_path)
    assert summary["target_source"] == "bag metadata (needle.target)"
    assert summary["targeting_error_m"] == pytest.approx(math.hypot(0.3e-3, 0.4e-3), abs=1e-12)
    assert summary["peak_force_n"] == pytest.approx(5.0, abs=1e-12)  # at t = 1 s, a sample time
    assert summary["peak_axial_force_n"] == pytest.approx(2.0, abs=1e-12)
    assert summary["puncture_time_s"] == 0.8
    assert summary["steps_lost"] == {"stage": 7, "swim": 0} and summary["steps_lost_total"] == 7
    assert summary["bending_energy_j"] == pytest.approx(1e-3 * 2.0)
    assert summary["profile"] == "prototype"  # the planner's recorded parameter
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["targeting_error_m"] == pytest.approx(summary["targeting_error_m"])
    for name in ("tip_path.png", "force_phase.png", "motor_steps.png", "joint_angles.png"):
        head = (tmp_path / name).read_bytes()[:8]
        assert head == PNG, name


def test_target_from_the_command_line_wins(tmp_path: Path) -> None:
    summary = write_report(BAG, out_dir=tmp_path, target_m=(0.22, 0.0))
    assert summary["target_source"] == "command line"
    assert summary["targeting_error_m"] == pytest.approx(0.003, abs=1e-12)


def test_planned_path_is_the_forward_kinematics_of_the_plan() -> None:
    data = extract(BAG)
    lengths = np.array([0.05, 0.04, 0.03])
    (path,) = planned_tip_paths(data, lengths_m=lengths, joint_order=("insertion", "theta2", "theta3"))
    # all angles 0: tip at insertion + L0 + L1 + L2 on the x axis
    assert path[:, 0] == pytest.approx(np.linspace(0.0, 0.02, 5) + 0.12)
    assert path[:, 1] == pytest.approx(np.zeros(5))


def test_puncture_time_falls_back_to_the_phase_change() -> None:
    from needle_cli.bag.report import summarize

    data = extract(BAG)
    data.puncture_time_s.clear()
    s = summarize(data, target=None, target_source="none")
    # log times are sample times: first 'punctured' sample at t = 0.8 s
    assert s["puncture_time_s"] == pytest.approx(0.8) and s["targeting_error_m"] is None


def test_report_and_info_verbs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert needle(["report", str(BAG), "--out", str(tmp_path / "r"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steps_lost_total"] == 7 and (tmp_path / "r" / "summary.json").is_file()
    assert needle(["bag", "info", str(BAG), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["readers_agree"] and info["message_count"] == 812 and info["duration_s"] == pytest.approx(2.0)
    counts = {t["topic"]: (t["count_rosbags"], t["count_mcap"]) for t in info["topics"]}
    assert counts["/needle/tip_pose"] == (100, 100) and counts["/needle/step_pulses"] == (4, 4)
    assert info["mcap_ros2_undecodable_types"] == ["needle_interfaces/action/Insert_FeedbackMessage"]
    assert needle(["bag", "info", str(tmp_path / "missing")]) == 2
    assert "not a bag" in capsys.readouterr().err
