"""A closed-loop insertion through the real graph reaches the target within 0.5 mm
under the default tissue and sensor noise, and the open-loop error on the same
target (the thesis's pre-planning: backlash and the tissue's deflection go
uncorrected) is reported beside it."""

from __future__ import annotations

from pathlib import Path

from rosutil import allocate_domain_id, ros_env

TARGET = (0.235, 0.002)


def test_closed_loop_reaches_the_target_and_beats_open_loop(tmp_path: Path) -> None:
    from needle_cli import operations
    from needle_cli.launcher import Launcher, graph_spec
    from needle_cli.rosclient import RigClient

    did = allocate_domain_id()
    client = RigClient("closed_loop", domain_id=did)
    launcher = Launcher(graph_spec(profile="prototype", backend="sim"), log_dir=tmp_path / "logs",
                        env=ros_env(did), client=client, out=lambda line: None)
    launcher.start()
    try:
        closed = operations.insert(client, target_xy_m=TARGET, closed_loop=True, duration_s=8.0, timeout_s=60.0)
        home = operations.insert(client, target_xy_m=(0.202, 0.0), closed_loop=True, duration_s=8.0, timeout_s=60.0)
        opened = operations.insert(client, target_xy_m=TARGET, closed_loop=False, duration_s=8.0, timeout_s=60.0)
    finally:
        launcher.shutdown()
        client.close()
    print(f"targeting error: closed loop {closed.error_m * 1e3:.3f} mm, open loop {opened.error_m * 1e3:.3f} mm")
    assert closed.success and closed.error_m < 0.5e-3, closed.message
    assert home.success, home.message
    assert opened.error_m > closed.error_m
