"""tests/conftest.py's keep_logs: a failed test's node logs outlive pytest's temp folders."""

from __future__ import annotations

from pathlib import Path

from conftest import keep_logs, kept_logs_dir


def test_every_log_is_copied_with_its_folders_and_nothing_else(tmp_path: Path) -> None:
    src = tmp_path / "src"
    (src / "rig_logs").mkdir(parents=True)
    (src / "rig_logs" / "driver.log").write_text("driver run 2\n")
    (src / "rig_logs" / "driver.1.log").write_text("driver run 1\n")
    (src / "peer.0.log").write_text("peer\n")
    (src / "bag.mcap").write_bytes(b"\0" * 10)
    dest = kept_logs_dir("tests/faults/test_restart.py::test_each[x/y]", into=tmp_path / "kept")
    assert dest.parent == tmp_path / "kept" and dest.name.endswith("-test_each_x_y_")
    assert keep_logs(src, dest) == 3
    copied = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert copied == ["peer.0.log", "rig_logs/driver.1.log", "rig_logs/driver.log"]
    assert (dest / "rig_logs" / "driver.1.log").read_text() == "driver run 1\n"


def test_no_log_no_folder(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    assert keep_logs(tmp_path / "src", tmp_path / "kept") == 0
    assert not (tmp_path / "kept").exists()
