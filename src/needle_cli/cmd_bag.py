"""``needle record``, ``needle replay``, ``needle report`` and ``needle bag info``.

The verbs only parse and print; the work is in :mod:`needle_cli.bag`.
rclpy is imported only by ``record`` and ``replay``: ``report`` and
``bag info`` read a bag without any ROS graph.

Exit status: 0 success; 1 a recording that lost messages, a replay whose
outputs differ from the recorded ones, or two readers that disagree; 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .main import finite_float, positive_float
from .output import CliError, emit, table

__all__ = ["register"]


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add ``record``, ``replay``, ``report`` and ``bag`` to ``sub``."""
    rec = sub.add_parser("record", help="record the rig's topics into a rosbag2 (MCAP) bag")
    rec.add_argument("bag", type=Path, metavar="BAG", help="bag directory to create")
    rec.add_argument("--topics", nargs="+", default=(), metavar="TOPIC",
                     help="record only these (default: every /needle topic, /clock, /diagnostics)")
    rec.add_argument("--duration", type=positive_float, default=None, metavar="S",
                     help="stop after S seconds (default: until SIGINT/SIGTERM)")
    rec.add_argument("--node-name", default=None, help="the recorder node's name")
    rec.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE",
                     help="store KEY=VALUE in the bag's custom_data (e.g. needle.target=0.2,0.003)")
    rec.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    rec.set_defaults(func=_record)

    rep = sub.add_parser("replay", help="feed one node its recorded inputs on sim time and compare its outputs")
    rep.add_argument("bag", type=Path, metavar="BAG")
    rep.add_argument("--node", required=True, choices=("driver", "tissue_sim", "planner"))
    rep.add_argument("--tolerance", action="append", default=[], metavar="NAME=VALUE",
                     help="abs=V, rel=V, stamp=S or FIELD=V (index-free path, e.g. pose.position.x=1e-6)")
    rep.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="node parameter (overrides the one recorded in the bag)")
    rep.add_argument("--rate", type=positive_float, default=1.0, help="pace relative to the recording (default 1)")
    rep.add_argument("--timeout", type=positive_float, default=20.0, metavar="S",
                     help="deadline for the node to come up and for each expected output (s)")
    rep.add_argument("--clock-hz", type=positive_float, default=100.0,
                     help="rate of the /clock synthesised from log times for a bag without /clock (Hz)")
    rep.add_argument("--executable", type=Path, default=None, help="start this file instead of the installed node")
    rep.add_argument("--determinism", action="store_true",
                     help="replay twice and also require the two replays to be identical bit for bit")
    rep.add_argument("--json", action="store_true")
    rep.set_defaults(func=_replay)

    rpt = sub.add_parser("report", help="plots and summary.json from a bag (no ROS graph needed)")
    rpt.add_argument("bag", type=Path, metavar="BAG")
    rpt.add_argument("--out", type=Path, required=True, metavar="DIR")
    rpt.add_argument("--target", nargs=2, type=finite_float, default=None, metavar=("X", "Y"),
                     help="target tip position (m); default: the bag's needle.target, else the plan's end")
    rpt.add_argument("--profile", default=None,
                     help="rig profile for the planned path's kinematics (default: the one the bag's nodes ran with)")
    rpt.add_argument("--json", action="store_true")
    rpt.set_defaults(func=_report)

    bag = sub.add_parser("bag", help="inspect bags")
    bag_sub = bag.add_subparsers(dest="bag_verb", metavar="SUBCOMMAND")
    bag_sub.required = True
    info = bag_sub.add_parser("info", help="topics, counts and duration, read with rosbags and with mcap")
    info.add_argument("bag", type=Path, metavar="BAG")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_info)


def _kv(items: list[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CliError(f"{what} {item!r}: expected KEY=VALUE")
        out[key] = value
    return out


def _record(args: argparse.Namespace) -> int:
    if args.bag.exists():
        raise CliError(f"{args.bag} exists already; a recording never overwrites a bag")
    from .bag.recorder_node import record

    stats = record(args.bag, topics=args.topics, duration_s=args.duration,
                   custom_data=_kv(args.meta, "--meta"), node_name=args.node_name)
    rows = [(t.topic, t.received, t.written, t.note) for t in stats.topics]
    text = table(("topic", "received", "written", "note"), rows) if rows else "no messages"
    text += f"\n{stats.received} received, {stats.written} written -> {stats.path}"
    emit(stats.as_dict(), as_json=args.json, text=text)
    return 0 if stats.complete else 1


def _replay(args: argparse.Namespace) -> int:
    from .bag.compare import format_comparisons, parse_tolerances
    from .bag.replay import NODE_SPECS, ReplayError, compare_replays, replay

    if not (args.bag / "metadata.yaml").is_file():
        raise CliError(f"{args.bag}: not a bag (no metadata.yaml)")
    spec = NODE_SPECS[args.node]
    try:
        tol = parse_tolerances(args.tolerance, base=spec.tolerances)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    params: dict[str, Any] = {k: _param_value(v) for k, v in _kv(args.param, "--param").items()}
    kwargs = dict(spec=spec, tolerances=tol, params=params, rate=args.rate, timeout_s=args.timeout,
                  clock_hz=args.clock_hz, executable=args.executable)
    try:
        result = replay(args.bag, **kwargs)
        second = replay(args.bag, **kwargs) if args.determinism else None
    except ReplayError as exc:
        sys.stderr.write(f"needle replay: {exc}\n")
        return 1
    payload = result.as_dict()
    text = result.summary() + "\n" + format_comparisons(result.comparisons)
    ok = result.ok
    if second is not None:
        same = compare_replays(result, second)
        ok = ok and all(c.ok for c in same)
        payload["determinism"] = {"ok": all(c.ok for c in same),
                                  "topics": {c.topic: {"identical": c.n_identical_bytes, "first": c.n_recorded,
                                                       "second": c.n_replayed} for c in same}}
        text += "\nreplay vs replay (bit for bit):\n" + format_comparisons(same)
    emit(payload, as_json=args.json, text=text)
    return 0 if ok else 1


def _param_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _report(args: argparse.Namespace) -> int:
    from .bag.report import write_report

    if not (args.bag / "metadata.yaml").is_file():
        raise CliError(f"{args.bag}: not a bag (no metadata.yaml)")
    target = tuple(args.target) if args.target else None
    summary = write_report(args.bag, out_dir=args.out, target_m=target, profile=args.profile)
    lines = [f"{k}: {v}" for k, v in summary.items() if not isinstance(v, (dict, list))]
    emit(summary, as_json=args.json, text="\n".join(lines) + f"\nwritten to {args.out}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from .bag.reading import bag_info

    if not (args.bag / "metadata.yaml").is_file():
        raise CliError(f"{args.bag}: not a bag (no metadata.yaml)")
    info = bag_info(args.bag)
    d = info.as_dict()
    rows = [(t.topic, t.msgtype, t.count_rosbags, t.count_mcap) for t in info.topics]
    text = "\n".join([
        f"bag:      {info.path}  ({info.storage}, rosbag2 version {info.version})",
        f"duration: {d['duration_s']:.3f} s   messages: {d['message_count']}",
        table(("topic", "type", "rosbags", "mcap"), rows) if rows else "(no topics)",
        "readers agree (counts, bytes, decoded values)" if info.consistent else "READERS DISAGREE",
    ])
    if info.mcap_undecodable:
        text += "\nmcap-ros2-support cannot decode (counted and compared as bytes): " + ", ".join(info.mcap_undecodable)
    rec = d["recorder"]
    if rec:
        text += f"\nrecorder: {rec['received']} received, {rec['written']} written"
    emit(d, as_json=args.json, text=text)
    return 0 if info.consistent else 1
