"""Graph verbs: ``needle up``, ``plan``, ``insert``, ``estop``, ``reset``,
``status`` and ``echo``. They parse, call :mod:`needle_cli.operations` or the
launcher, and print. On a full ROS 2 install the plain equivalents are given in
the README (``ros2 service call /needle/plan ...`` and so on)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from .output import CliError, emit, table, to_jsonable

__all__ = ["register"]

STRATEGIES = ("cubic", "spline", "wave", "min_energy")


def _finite(text: str) -> float:
    from .main import finite_float

    return finite_float(text)


def _nonneg(text: str) -> float:
    from .main import nonneg_float

    return nonneg_float(text)


def _priority(text: str) -> int:
    from needle_core.realtime import PRIORITY_MAX, priority_problem

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer 0..{PRIORITY_MAX}") from None
    problem = priority_problem(value, name="")  # argparse names the option: "argument --realtime-priority: ..."
    if problem:
        raise argparse.ArgumentTypeError(problem.removeprefix(": "))
    return value


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("up", help="bring the rig's graph up, one process per node")
    p.add_argument("--profile", default="prototype")
    p.add_argument("--backend", choices=("sim", "daqmx", "gpiod"), default="sim")
    p.add_argument("--record", metavar="BAG", help="record every /needle topic into this rosbag2 (MCAP) bag")
    p.add_argument("--tissue-profile", default=None)
    p.add_argument("--thrust-model", choices=("torque", "thesis_literal"), default=None)
    p.add_argument("--log-dir", default=None, help="where each node's output goes (default out/logs/<time>)")
    p.add_argument("--realtime-priority", type=_priority, default=0, metavar="N",
                   help="start every node but the driver (which has its own) on SCHED_FIFO at priority N, "
                        "the planner at N+5 and the simulators at N+2, each node's middleware threads 10 above it "
                        "(1..99; needs root, CAP_SYS_NICE or ulimit -r, else each node warns and runs as usual); "
                        "0 (default): normal scheduling")
    p.add_argument("--driver-realtime-priority", type=_priority, default=None, metavar="N",
                   help="the driver's SCHED_FIFO priority, above the rest so that its e-stop and step stream run "
                        "when due (default 60; 0: normal scheduling)")
    p.set_defaults(func=_up)

    p = sub.add_parser("plan", help="plan an insertion (/needle/plan); nothing moves")
    p.add_argument("--target", nargs=2, type=_finite, metavar=("X", "Y"), required=True, help="m, world frame")
    p.add_argument("--strategy", choices=STRATEGIES, default="cubic")
    p.add_argument("--duration", type=_nonneg, default=0.0, help="s (0 = the planner's default)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_plan)

    p = sub.add_parser("insert", help="insert to a target (/needle/insert); Ctrl-C cancels")
    p.add_argument("--target", nargs=2, type=_finite, metavar=("X", "Y"), required=True, help="m, world frame")
    p.add_argument("--open-loop", action="store_true", help="plan once and run (the thesis's pre-planning)")
    p.add_argument("--duration", type=_nonneg, default=0.0, help="s (0 = default)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_insert)

    p = sub.add_parser("estop", help="stop all pulses now and latch (/needle/estop)")
    p.set_defaults(func=lambda a: _trigger("/needle/estop"))
    p = sub.add_parser("reset", help="clear a latched e-stop (/needle/reset)")
    p.set_defaults(func=lambda a: _trigger("/needle/reset"))

    p = sub.add_parser("status", help="nodes, driver lifecycle state, faults, steps lost")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_status)

    p = sub.add_parser("echo", help="print messages of one of the rig's topics")
    p.add_argument("topic")
    p.add_argument("--count", type=int, default=0, help="stop after N messages (0 = until Ctrl-C)")
    p.add_argument("--timeout", type=_nonneg, default=0.0, help="give up after S seconds (0 = never)")
    p.set_defaults(func=_echo)


# ---------------------------------------------------------------------- up
def _up(args: argparse.Namespace) -> int:
    from .launcher import Launcher, graph_spec
    from .rosclient import GraphError

    from needle_core.profiles import load_profile

    load_profile(args.profile)  # a bad profile name fails here, with the choices
    specs = graph_spec(
        profile=args.profile,
        backend=args.backend,
        tissue_profile=args.tissue_profile,
        record=args.record,
        thrust_model=args.thrust_model,
        realtime_priority=args.realtime_priority,
        **({} if args.driver_realtime_priority is None else {"driver_realtime_priority": args.driver_realtime_priority}),
    )
    log_dir = Path(args.log_dir or f"out/logs/{time.strftime('%Y%m%d-%H%M%S')}")
    launcher = Launcher(specs, log_dir=log_dir)
    launcher.install_signal_handlers()
    fifo = [f"{sp.name} {sp.params['realtime_priority']}" for sp in specs if sp.params.get("realtime_priority")]
    rt = f"; SCHED_FIFO: {', '.join(fifo)}" if fifo else ""
    print(f"needle up: profile {args.profile}, backend {args.backend}{rt}; node logs in {log_dir}")
    try:
        launcher.start()
    except GraphError as exc:
        print(f"needle up: {exc}", file=sys.stderr)
        return 1
    print("needle up: graph ready; Ctrl-C stops it")
    code = launcher.monitor()
    print("needle up: shutting down")
    launcher.shutdown()
    print("needle up: all nodes stopped")
    return code


# -------------------------------------------------------------------- plan
def _plan(args: argparse.Namespace) -> int:
    from . import operations
    from .rosclient import RigClient

    with RigClient() as client:
        out = operations.plan(
            client, target_xy_m=tuple(args.target), strategy=args.strategy, duration_s=args.duration
        )
    payload = to_jsonable(out.__dict__)
    if not out.success:
        emit({"error": out.message, **payload}, as_json=args.json, text=f"plan failed: {out.message}")
        return 1
    rows = [
        ("strategy", args.strategy),
        ("points", out.n_points),
        ("duration (s)", out.duration_s),
        ("final q", ", ".join(f"{v:.6g}" for v in out.final_positions)),
        ("predicted tip (m)", f"{out.tip_end_xy_m[0]:.6f}, {out.tip_end_xy_m[1]:.6f}"),
        ("bending energy (J)", out.bending_energy_j),
    ]
    emit(payload, as_json=args.json, text=table(("", "value"), rows))
    return 0


# ------------------------------------------------------------------ insert
def _bar(p: Any, width: int = 30) -> str:
    filled = int(round(max(0.0, min(1.0, p.progress)) * width))
    force = "  --  " if math.isnan(p.axial_force_n) else f"{p.axial_force_n:6.3f}"
    return (
        f"\r[{'#' * filled}{'.' * (width - filled)}] {100 * p.progress:5.1f}%  "
        f"{p.phase:<10} distance {1000 * p.distance_m:7.3f} mm  force {force} N"
    )


def _insert(args: argparse.Namespace) -> int:
    from . import operations
    from .rosclient import RigClient

    cancel = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: cancel.set())
    tty = sys.stdout.isatty() and not args.json
    try:
        with RigClient() as client:
            out = operations.insert(
                client,
                target_xy_m=tuple(args.target),
                closed_loop=not args.open_loop,
                duration_s=args.duration,
                on_feedback=(lambda p: (sys.stdout.write(_bar(p)), sys.stdout.flush())) if tty else None,
                cancel=cancel,
            )
    finally:
        signal.signal(signal.SIGINT, previous)
    if tty:
        sys.stdout.write("\n")
    payload = {k: v for k, v in out.__dict__.items() if k != "feedback"}
    text = table(
        ("", "value"),
        [
            ("result", "cancelled" if out.cancelled else ("success" if out.success else "failed")),
            ("message", out.message),
            ("final tip (m)", f"{out.final_tip_xy_m[0]:.6f}, {out.final_tip_xy_m[1]:.6f}"),
            ("targeting error (mm)", 1000 * out.error_m),
            ("duration (s)", out.duration_s),
            ("feedback messages", out.feedback_count),
        ],
    )
    emit(to_jsonable(payload), as_json=args.json, text=text)
    return 0 if out.success else (130 if out.cancelled else 1)


def _trigger(name: str) -> int:
    from .rosclient import RigClient

    with RigClient() as client:
        ok, message = client.trigger(name)
    print(f"{name}: {'ok' if ok else 'refused'}: {message}")
    return 0 if ok else 1


# ------------------------------------------------------------------ status
def _status(args: argparse.Namespace) -> int:
    from . import operations
    from .rosclient import RigClient

    with RigClient() as client:
        st = operations.status(client)
    if args.json:
        print(json.dumps(to_jsonable(st)))
        return 0
    print("nodes:        " + (", ".join(st["nodes"]) or "none"))
    print("driver state: " + st["driver_state"])
    print("faults:       " + (", ".join(f"{k}: {v}" for k, v in st["faults"].items()) or "none"))
    print("steps lost:   " + (", ".join(f"{k}: {v}" for k, v in st["steps_lost"].items()) or "none reported"))
    for name, vals in sorted(st["diagnostics"].items()):
        shown = ", ".join(f"{k}={v}" for k, v in vals.items() if not k.startswith("_"))
        print(f"  [{name}] {vals.get('_message', '')}  {shown}")
    return 0


# -------------------------------------------------------------------- echo
def _echo(args: argparse.Namespace) -> int:
    from .msgtext import message_to_text

    from .rosclient import TOPIC_TYPES, RigClient

    if args.topic not in TOPIC_TYPES:
        raise CliError(f"topic {args.topic!r} is not one of the rig's topics: {', '.join(TOPIC_TYPES)}")
    stop = threading.Event()
    count = [0]

    def show(msg: Any) -> None:
        sys.stdout.write(message_to_text(msg) + "\n---\n")
        sys.stdout.flush()
        count[0] += 1
        if args.count and count[0] >= args.count:
            stop.set()

    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        with RigClient() as client:
            from .rosclient import import_type

            client.node.create_subscription(import_type(TOPIC_TYPES[args.topic]), args.topic, show, 10)
            stop.wait(args.timeout if args.timeout > 0 else None)
    finally:
        signal.signal(signal.SIGINT, previous)
    return 0 if count[0] or not args.timeout else 1
