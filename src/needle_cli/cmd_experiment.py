"""``needle experiment swim-wave|targets``: the thesis's Ch 6 experiments in the
simulation, our numbers beside the thesis's."""

from __future__ import annotations

import argparse

from .output import emit, table, to_jsonable

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from .main import nonneg_float

    p = sub.add_parser("experiment", help="the thesis's Ch 6 experiments, in simulation")
    verbs = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    verbs.required = True
    s = verbs.add_parser("swim-wave", help="50 swim-wave steps each way, 12 repetitions (Ch 6.2.1)")
    s.add_argument("--steps", type=int, default=50)
    s.add_argument("--repetitions", type=int, default=12)
    s.add_argument("--noise-sigma", type=nonneg_float, default=5e-5, help="sensor noise (m)")
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_swim)
    t = verbs.add_parser("targets", help="the two pre-defined targets, 12 insertions each (Ch 6.2.2)")
    t.add_argument("--insertions", type=int, default=12)
    t.add_argument("--noise-sigma", type=nonneg_float, default=5e-5, help="sensor noise (m)")
    t.add_argument("--seed", type=int, default=2)
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=_targets)


def _positive(name: str, value: int) -> None:
    from .output import CliError

    if value < 1:
        raise CliError(f"--{name}: got {value}, expected an integer >= 1")


def _swim(args: argparse.Namespace) -> int:
    from needle_core.experiments import swim_wave

    _positive("steps", args.steps)
    _positive("repetitions", args.repetitions)
    res = swim_wave(steps=args.steps, repetitions=args.repetitions, noise_sigma_m=args.noise_sigma, seed=args.seed)
    rows = [
        (
            r.rotation,
            r.magnitude_m * 1e3,
            r.angle_deg,
            r.angle_fig69_deg,
            r.std_magnitude_m * 1e3,
            r.thesis_magnitude_m * 1e3,
            r.thesis_angle_deg,
        )
        for r in res
    ]
    text = (
        f"Swim-wave experiment (Ch 6.2.1): {args.steps} steps each way, {args.repetitions} repetitions, "
        f"sensor noise {args.noise_sigma * 1e3:g} mm\n"
        + table(("rotation", "ours mm", "ours deg (needle)", "ours deg (Fig 6.9)", "std mm", "thesis mm", "thesis deg"), rows)
        + "\nThe gain and backlash are fitted to the thesis's magnitudes, so the magnitudes agree by construction;"
        "\nthe directions cannot both match: the kinematics move the tip almost purely sideways (docs/thesis-errata.md)."
    )
    emit({"results": [r._asdict() for r in res]}, as_json=args.json, text=text)
    return 0


def _targets(args: argparse.Namespace) -> int:
    from needle_core.experiments import targets

    _positive("insertions", args.insertions)
    res = targets(insertions=args.insertions, noise_sigma_m=args.noise_sigma, seed=args.seed)
    rows = [
        (r.name, f"{r.target_xy_m[0]:.5f}, {r.target_xy_m[1]:.5f}", r.mean_error_m * 1e3, r.max_error_m * 1e3, r.thesis_mean_error_m * 1e3)
        for r in res
    ]
    text = (
        f"Pre-defined targets (Ch 6.2.2): 40 swim-wave + 5000 forward steps, {args.insertions} insertions each, "
        "through the tissue and sensor models\n"
        + table(("target", "target x, y (m)", "ours mean mm", "ours max mm", "thesis mean mm"), rows)
    )
    emit({"results": [to_jsonable(r._asdict()) for r in res]}, as_json=args.json, text=text)
    return 0
