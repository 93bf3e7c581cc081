"""``needle sim``: the tissue simulation without ROS.

``needle sim case I|II|III|IV``
    The Ch 5.5 force assumptions with the Ch 5.4 actuation: a tip-trajectory table
    (or one JSON object with ``--json``) and, with ``--plot``, Figs 5.8-5.17-style
    trajectories. The output says where the result differs from the thesis's.
``needle sim insert``
    A straight insertion into a tissue profile: puncture time and the force components.

Units: SI in JSON (m, s, N, N m, rad); the table shows mm, um and degrees where labelled.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from needle_core.profiles import load_profile
from needle_core.tissue.cases import CASE_TEXT, THESIS_COMPARISON, CaseConfig, CaseResult, ForceCase, run_case
from needle_core.tissue.profile import load_tissue_profile
from needle_core.tissue.simulator import SimConfig, TissueSimulator

from .main import positive_float
from .output import CliError, emit, table

__all__ = ["register", "case_payload"]


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add the ``sim`` verb group to ``sub``."""
    sim = sub.add_parser("sim", help="tissue simulation: the Ch 5 force cases, insertions")
    sim_sub = sim.add_subparsers(dest="sim_verb", metavar="SUBCOMMAND")
    sim_sub.required = True

    case = sim_sub.add_parser("case", help="one of the four Ch 5.5 force assumptions")
    case.add_argument("case", choices=[c.value for c in ForceCase], help="I, II, III or IV")
    case.add_argument("--profile", default="prototype", help="rig profile (name or .yaml path)")
    case.add_argument("--duration", type=positive_float, default=16.0, help="simulated time (s)")
    case.add_argument("--unit", choices=("deg", "rad"), default="deg",
                      help="unit of the Ch 5.4 amplitude 2 (default deg; rad folds the links)")
    case.add_argument("--every", type=positive_float, default=2.0, help="table row spacing (s)")
    case.add_argument("--plot", metavar="PNG", help="write the tip trajectories to this PNG")
    case.add_argument("--json", action="store_true", help="print one JSON object")
    case.set_defaults(func=_case)

    ins = sim_sub.add_parser("insert", help="straight insertion into a tissue profile")
    ins.add_argument("--profile", default="prototype", help="rig profile (name or .yaml path)")
    ins.add_argument("--tissue", default="liver", help="tissue profile (name or .yaml path)")
    ins.add_argument("--depth", type=positive_float, default=0.04, help="insertion travel (m)")
    ins.add_argument("--speed", type=positive_float, default=0.003, help="insertion speed (m/s)")
    ins.add_argument("--every", type=positive_float, default=1.0, help="table row spacing (s)")
    ins.add_argument("--json", action="store_true", help="print one JSON object")
    ins.set_defaults(func=_insert)


def case_payload(result: CaseResult, *, every_s: float) -> dict[str, Any]:
    """The JSON object of one case: samples every ``every_s`` and a summary."""
    t = result.t_s
    pick = [i for i, ti in enumerate(t) if abs(ti / every_s - round(ti / every_s)) < 1e-6]
    y = result.tip_m[:, 1]
    i_min, i_max = int(np.argmin(y)), int(np.argmax(y))
    samples = [
        {
            "t_s": float(t[i]),
            "insertion_m": float(result.q[i, 0]),
            "theta_rad": [float(v) for v in result.q[i, 1:]],
            "tip_x_m": float(result.tip_m[i, 0]),
            "tip_y_m": float(result.tip_m[i, 1]),
            "deflection_m": float(result.deflection_m[i]),
            "stage_load_n": float(result.stage_load_n[i]),
            "joint_load": [float(v) for v in result.joint_load[i]],
        }
        for i in pick
    ]
    return {
        "case": result.case.value,
        "description": CASE_TEXT[result.case],
        "angle_unit": result.config.angle_unit,
        "amplitude": result.config.amplitude,
        "cutting_force_n": result.config.cutting_force_n,
        "friction_steps_n": list(result.config.friction_steps_n),
        "samples": samples,
        "summary": {
            "tip_y_min_m": float(y[i_min]),
            "t_at_tip_y_min_s": float(t[i_min]),
            "tip_y_max_m": float(y[i_max]),
            "t_at_tip_y_max_s": float(t[i_max]),
            "tip_x_travel_m": float(result.tip_m[-1, 0] - result.tip_m[0, 0]),
            "max_abs_deflection_m": float(np.max(np.abs(result.deflection_m))),
            "max_stage_load_n": float(np.max(result.stage_load_n)),
            "min_stage_load_n": float(np.min(result.stage_load_n)),
        },
        "thesis_comparison": THESIS_COMPARISON,
    }


def _case(args: argparse.Namespace) -> int:
    rig = load_profile(args.profile)
    config = CaseConfig(duration_s=args.duration, angle_unit=args.unit)
    if args.every < config.sample_s:
        raise CliError(f"--every: {args.every:g} s is below the sample period {config.sample_s:g} s")
    result = run_case(args.case, rig=rig, config=config)
    payload = case_payload(result, every_s=args.every)
    if args.plot:
        from .plots_sim import plot_case

        others = {c: run_case(c, rig=rig, config=config) for c in ForceCase if c is not result.case}
        payload["plot"] = str(plot_case(result=result, others=others, out_path=args.plot))
    def clean(v: float) -> float:
        return 0.0 if abs(v) < 1e-12 else v

    rows = [
        tuple(clean(v) for v in (
            s["t_s"],
            1e3 * s["insertion_m"],
            math.degrees(s["theta_rad"][0]),
            math.degrees(s["theta_rad"][1]),
            1e3 * s["tip_x_m"],
            1e3 * s["tip_y_m"],
            1e6 * s["deflection_m"],
            s["stage_load_n"],
            s["joint_load"][1],
            s["joint_load"][2],
        ))
        for s in payload["samples"]
    ]
    sm = payload["summary"]
    text = "\n".join(
        [
            f"Case {result.case.value}: {CASE_TEXT[result.case]}",
            f"Actuation (Ch 5.4): 3 mm/s forward; joint amplitude 2 {config.angle_unit}, integrated from rest.",
            f"Cutting {config.cutting_force_n:g} N; friction steps {list(config.friction_steps_n)} N, 1 s each.",
            "",
            table(
                ["t s", "ins mm", "th2 deg", "th3 deg", "tip x mm", "tip y mm", "defl um", "stage N",
                 "tau2 Nm", "tau3 Nm"],
                rows,
                fmt="{:.4g}",
            ),
            "",
            f"Tip y: min {1e3 * sm['tip_y_min_m']:.4g} mm at t = {sm['t_at_tip_y_min_s']:.3g} s, "
            f"max {1e3 * sm['tip_y_max_m']:.4g} mm at t = {sm['t_at_tip_y_max_s']:.3g} s; "
            f"largest link deflection {1e6 * sm['max_abs_deflection_m']:.3g} um.",
            "",
            "Compared with the thesis: " + THESIS_COMPARISON,
        ]
        + ([f"Plot: {payload['plot']}"] if "plot" in payload else [])
    )
    emit(payload, as_json=args.json, text=text)
    return 0


def _insert(args: argparse.Namespace) -> int:
    rig = load_profile(args.profile)
    tissue = load_tissue_profile(args.tissue)
    sim = TissueSimulator(rig=rig, tissue=tissue, config=SimConfig())
    dt = 1.0 / sim.config.rate_hz
    n = int(round(args.depth / args.speed / dt))
    stride = max(1, int(round(args.every / dt)))
    zeros = [0.0] * rig.n_revolute
    samples = []
    for k in range(n + 1):
        t = k * dt
        o = sim.step(t, [args.speed * t] + zeros, [args.speed] + zeros)
        if k % stride == 0 or k == n:
            samples.append(
                {
                    "t_s": t,
                    "phase": o.phase,
                    "layer": o.layer,
                    "depth_m": o.depth_m,
                    "inserted_length_m": o.inserted_length_m,
                    "stiffness_force_n": o.stiffness_force_n,
                    "cutting_force_n": o.cutting_force_n,
                    "friction_force_n": o.friction_force_n,
                    "axial_force_n": o.axial_force_n,
                }
            )
    punct = [p - (sim.t_start_s or 0.0) for p in sim.axial.puncture_times_s]
    payload = {
        "tissue": tissue.name,
        "speed_mps": args.speed,
        "puncture_times_s": {l.name: (None if math.isnan(p) else p) for l, p in zip(tissue.layers, punct)},
        "peak_axial_force_n": max(s["axial_force_n"] for s in samples),
        "samples": samples,
    }
    rows = [
        (s["t_s"], s["phase"], s["layer"] or "-", 1e3 * s["depth_m"], s["stiffness_force_n"],
         s["cutting_force_n"], s["friction_force_n"], s["axial_force_n"])
        for s in samples
    ]
    lines = [f"Insertion into '{tissue.name}' at {1e3 * args.speed:g} mm/s", ""]
    lines.append(table(["t s", "phase", "layer", "depth mm", "stiff N", "cut N", "fric N", "total N"], rows,
                       fmt="{:.4g}"))
    lines.append("")
    for name, p in payload["puncture_times_s"].items():
        lines.append(f"Puncture of {name}: " + ("none" if p is None else f"t = {p:.4g} s"))
    emit(payload, as_json=args.json, text="\n".join(lines))
    return 0
