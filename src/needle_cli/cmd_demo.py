"""``needle demo``: the main job (``make demo``).

1. The thesis's worked example (Ch 3, Eq 3.8 and Appendix A) through the model
   core, printed as a table: our numbers beside the thesis's.
2. The simulated graph (prototype profile, sim backend) brought up with the
   recorder; a closed-loop insertion to a target inside the tissue; the same
   target open loop after retracting; the report of the bag; the targeting
   errors and where the files are; shutdown.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .output import table

__all__ = ["register", "worked_example", "DEFAULT_TARGET_M"]

# Inside the default liver-like tissue (surface at x = 0.205 m), 2 mm lateral
# (the calibrated mechanism reaches about 2.9 mm sideways at the crank's dead centre):
# about 25 mm deep along the insertion axis, reachable with the 5 cm stroke.
DEFAULT_TARGET_M = (0.235, 0.002)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="the main job: worked example, then a recorded closed-loop insertion")
    p.add_argument("--example-only", action="store_true", help="print the worked example and stop")
    p.add_argument("--target", nargs=2, type=float, default=DEFAULT_TARGET_M, metavar=("X", "Y"))
    p.add_argument("--out", default="out/demo", help="bag, report and logs go here")
    p.add_argument("--duration", type=float, default=8.0, help="s per insertion")
    p.set_defaults(func=_demo)


def worked_example() -> str:
    """The thesis's Ch 3 worked example, computed, beside the printed numbers."""
    from needle_core.kinematics import forward_kinematics
    from needle_core.profiles import load_profile
    from needle_core.trajectory import thesis_eq_3_8, thesis_eq_3_8_literal
    from needle_core.wave import appendix_a_joint_values

    prof = load_profile("thesis4")
    traj = thesis_eq_3_8()
    lines = ["Worked example (thesis Ch 3): Eq 3.8, rest-to-rest cubics, qf = [0.05 m, 0.01, 0.02, 0.03 rad], tf = 5 s",
             "thesis4 profile: carrier + 3 links of 0.05 m (Eq 3.10)", ""]
    rows = []
    printed = thesis_eq_3_8_literal()
    for t in np.linspace(0.0, 5.0, 6):
        s = traj.sample(np.array([t]))
        q = s.q[0]
        tip = forward_kinematics(prof.geometry.lengths_m, q).tip
        rows.append(
            (f"{t:.0f}", q[0] * 1000, q[1], q[2], q[3], printed[1].position(t), tip.x_m * 1000, tip.y_m * 1000)
        )
    lines.append(
        table(
            ("t s", "x mm", "theta2 rad", "theta3 rad", "theta4 rad", "theta2 printed", "tip x mm", "tip y mm"),
            rows,
            fmt="{:.5g}",
        )
    )
    end = traj.sample(np.array([5.0]))
    lines.append("")
    lines.append(
        f"End state: velocities {np.array2string(end.qd[0], precision=3)} (rest); the printed theta2 line "
        f"ends at {printed[1].position(5.0):.3f} rad moving {printed[1].velocity(5.0):.3f} rad/s "
        "(its cubic term has the wrong sign; docs/thesis-errata.md)."
    )
    a = appendix_a_joint_values()
    lines.append("")
    lines.append("Appendix A: joint values dy/dt of y = (x + x^2) sin(kx + wt) at t = 5 s (Eq 7.3)")
    lines.append(
        table(
            ("joint", "x m", "computed", "printed"),
            [(f"theta{i + 2}", x, c, p) for i, (x, c, p) in enumerate(zip(a.x_m, a.computed, a.printed))],
        )
    )
    lines.append("The printed 0.01, 0.02, 0.03 do not follow from the formula; Eq 3.8 uses the printed values.")
    try:
        from needle_core.steps import solve_step_times
        from needle_core.actuation import JointTrajectoryData  # noqa: F401

        lines.append("")
        lines.append(_stage_steps_line(prof, traj, solve_step_times))
    except ImportError:
        pass
    return "\n".join(lines)


def _stage_steps_line(prof: Any, traj: Any, solve: Any) -> str:
    from needle_core.steps import ActuatorTrack

    per_step = prof.stage.units_per_step
    track = ActuatorTrack(
        t_s=np.array([0.0, 5.0]),
        pos_steps=np.array([0.0, 0.05 / per_step]),
        vel_steps_per_s=np.array([0.0, 0.0]),
    )
    sched = solve(track)
    return (
        f"Forward stage: {len(sched.times_s)} steps of {per_step * 1e6:.0f} um for the 5 cm stroke "
        f"(Ch 6: 5000 steps); first step at {sched.times_s[0] * 1000:.2f} ms, last at {sched.times_s[-1]:.4f} s."
    )


def _demo(args: argparse.Namespace) -> int:
    print(worked_example())
    sys.stdout.flush()
    if args.example_only:
        return 0
    return _graph_job(target=(float(args.target[0]), float(args.target[1])), out=Path(args.out), duration_s=args.duration)


def _graph_job(*, target: tuple[float, float], out: Path, duration_s: float) -> int:
    from . import operations
    from .launcher import Launcher, graph_spec
    from .rosclient import GraphError

    t_start = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    bag = out / f"insertion-{stamp}"
    print("")
    print(f"Simulated graph (prototype profile, sim backend), recording to {bag}")
    launcher = Launcher(graph_spec(profile="prototype", backend="sim", record=str(bag)), log_dir=out / f"logs-{stamp}")
    launcher.install_signal_handlers()
    try:
        launcher.start()
        client = launcher.client
        print(f"Closed-loop insertion to ({target[0]:.4f}, {target[1]:.4f}) m ...")
        closed = operations.insert(client, target_xy_m=target, closed_loop=True, duration_s=duration_s)
        print(f"  {'success' if closed.success else 'FAILED'}: error {closed.error_m * 1000:.3f} mm ({closed.message})")
        home = operations.insert(client, target_xy_m=(_home_x(), 0.0), closed_loop=True, duration_s=duration_s)
        print(f"  retracted to the start: error {home.error_m * 1000:.3f} mm")
        print("Open-loop insertion to the same target (the thesis's pre-planning) ...")
        opened = operations.insert(client, target_xy_m=target, closed_loop=False, duration_s=duration_s)
        print(f"  {'success' if opened.success else 'FAILED'}: error {opened.error_m * 1000:.3f} mm ({opened.message})")
        st = operations.status(client, wait_s=1.0)
    except GraphError as exc:
        print(f"needle demo: {exc}", file=sys.stderr)
        launcher.shutdown()
        return 1
    finally:
        pass
    launcher.shutdown()
    report_dir = out / f"report-{stamp}"
    rep = subprocess.run(
        [str(Path(sys.prefix) / "bin" / "needle"), "report", str(bag), "--out", str(report_dir)],
        capture_output=True,
        text=True,
    )
    summary: dict[str, Any] = {}
    if rep.returncode == 0 and (report_dir / "summary.json").exists():
        summary = json.loads((report_dir / "summary.json").read_text())
    print("")
    print(
        table(
            ("", "closed loop", "open loop"),
            [
                ("targeting error (mm)", closed.error_m * 1000, opened.error_m * 1000),
                ("result", closed.message, opened.message),
                ("duration (s)", closed.duration_s, opened.duration_s),
            ],
        )
    )
    print("")
    print(f"bag:     {bag}")
    print(f"report:  {report_dir}" + ("" if rep.returncode == 0 else f" (report failed: {rep.stderr.strip()[-300:]})"))
    if summary:
        print("summary: " + ", ".join(f"{k}={_fmt(v)}" for k, v in summary.items() if not isinstance(v, (dict, list))))
    if st.get("steps_lost"):
        print("steps lost: " + ", ".join(f"{k}: {v}" for k, v in st["steps_lost"].items()))
    print(f"demo finished in {time.monotonic() - t_start:.1f} s")
    return 0 if closed.success and rep.returncode == 0 else 1


def _home_x() -> float:
    from needle_core.profiles import load_profile

    prof = load_profile("prototype")
    return float(prof.geometry.lengths_m.sum()) + 0.002


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) and math.isfinite(v) else str(v)
