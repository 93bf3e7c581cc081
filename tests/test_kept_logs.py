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


def test_a_run_hung_with_the_gil_held_ends_with_every_stack_written(tmp_path: Path) -> None:
    # A test blocked in C with the GIL held (a libc sleep through ctypes.PyDLL, as Fast DDS's
    # deadlock holds it): pytest-timeout cannot act, faulthandler's C watchdog can.
    import os
    import subprocess
    import sys
    import time

    test = tmp_path / "test_blocked.py"
    test.write_text("import ctypes, pytest\n\n@pytest.mark.timeout(1)\n"
                    "def test_blocked_with_the_gil_held():\n    ctypes.PyDLL(None).sleep(60)\n")
    here = Path(__file__).resolve().parent
    env = dict(os.environ, NEEDLE_HANG_MARGIN_S="2", PYTHONPATH=str(here))
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "conftest", "-p", "no:randomly",
                          "-p", "no:cacheprovider", "-o", "timeout_method=thread", str(test)], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=50)
    took = time.monotonic() - t0
    assert run.returncode != 0 and took < 40, (run.returncode, took, run.stdout[-2000:])
    hangs = sorted((here.parent / "out" / "test-logs" / "hangs").glob("*-test_blocked_with_the_gil_held.txt"))
    assert hangs, run.stdout[-2000:]
    text = hangs[-1].read_text()
    assert "still running 3 s after it started" in text and "test_blocked.py" in text and "Timeout" in text
    hangs[-1].unlink()
