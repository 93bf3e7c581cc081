"""The thesis's own numbers stall the stage: with Table 6.1's 0.53 N read as the
thrust (thrust_model thesis_literal), the tissue's force on the needle (the
capsule's stiffness force up to its 1.5 N puncture force, then the 0.94 N
cutting force of Ch 5.3) exceeds it. The whole graph (tissue_sim -> stage load
-> hardware_sim) must show the stall: steps lost, the needle short of the
target, the insertion not reported as a success."""

from __future__ import annotations

from pathlib import Path

from rosutil import allocate_domain_id, ros_env, wait_for

TARGET = (0.235, 0.002)


def test_thesis_literal_thrust_stalls_in_tissue_and_is_reported(tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from needle_cli import operations
    from needle_cli.launcher import Launcher, graph_spec
    from needle_cli.rosclient import RigClient

    did = allocate_domain_id()
    client = RigClient("stall", domain_id=did)
    launcher = Launcher(
        graph_spec(profile="prototype", backend="sim", thrust_model="thesis_literal"),
        log_dir=tmp_path / "logs",
        env=ros_env(did),
        client=client,
        out=lambda line: None,
    )
    launcher.start()
    try:
        hw: dict[str, dict[str, str]] = {}
        client.node.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: hw.update({k: v for k, v in operations.diagnostics_values(m).items() if k == "hardware_sim"}),
            50,
        )
        executed = client.latest("/needle/motor_states_executed")
        out = operations.insert(client, target_xy_m=TARGET, closed_loop=False, duration_s=6.0)
        assert not out.success
        assert out.final_tip_xy_m[0] < TARGET[0] - 0.01  # it did not pretend to advance
        wait_for(lambda: "hardware_sim" in hw and int(hw["hardware_sim"]["stage.lost"]) > 0, timeout_s=5.0,
                 what="lost steps on /diagnostics")
        d = hw["hardware_sim"]
        assert d["stage.thrust_model"] == "thesis_literal"
        assert float(d["stage.thrust_n"]) == 0.53
        assert int(d["stage.lost"]) > 1000  # most of the 3500-step insertion
        names = list(executed.msg.name)
        lost = executed.msg.effort[names.index("stage")]
        assert lost > 1000  # the same count on /needle/motor_states_executed (sampled at another instant)
    finally:
        launcher.shutdown()
        client.close()
