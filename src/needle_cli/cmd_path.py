"""``needle path optimize``: the thesis's Ch 4 optimisation next to the well-posed min-energy path.

Prints, for every increment of depth, what the thesis's method (minimise Eq 4.6
under Eq 4.5, warm-started) converges to and its Eq 4.5 residual; Eq 4.7's
(0.01, -0.04, 71) with its residual and the EI that would satisfy Eq 4.5; and
the min-energy path reaching a lateral offset at the depth.
"""

from __future__ import annotations

import argparse
from typing import Any

from needle_core.path_optimization import (
    THESIS_EQ_4_7,
    PathResult,
    curvature_limit_from_joints,
    eq_4_7_assessment,
    k_bounds_from_links,
    solve_min_energy_path,
    solve_thesis_increments,
)
from needle_core.profiles import load_profile

from .main import finite_float, positive_float
from .output import CliError, emit, table

__all__ = ["register"]


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add the ``path`` verb group (``optimize``) to the top-level subparsers."""
    path = sub.add_parser("path", help="energy-optimal swim-wave paths (Ch 4)")
    path_sub = path.add_subparsers(dest="path_verb", metavar="SUBCOMMAND")
    path_sub.required = True
    opt = path_sub.add_parser("optimize", help="thesis Ch 4 method per increment vs Eq 4.7, and the min-energy path")
    opt.add_argument("--depth", type=positive_float, default=0.24, metavar="D", help="final depth (m, default 0.24)")
    opt.add_argument("--step", type=positive_float, default=0.01, metavar="S", help="increment (m, default 0.01)")
    opt.add_argument("--offset", type=finite_float, default=0.002, metavar="Y",
                     help="lateral target at the depth for the min-energy path (m, default 0.002)")
    opt.add_argument("--profile", default="prototype", metavar="P", help="profile for EI and link limits")
    opt.add_argument("--EI", dest="ei", type=positive_float, default=None, metavar="EI",
                     help="flexural rigidity (N m^2); default the profile's")
    opt.add_argument("--max-force", type=positive_float, default=None, metavar="F",
                     help="lateral tissue force limit (N) for the min-energy path")
    opt.add_argument("--tissue-stiffness", type=positive_float, default=None, metavar="K",
                     help="tissue stiffness (N/m) for --max-force")
    opt.add_argument("--json", action="store_true", help="print one JSON object")
    opt.add_argument("--plot", default=None, metavar="OUT.png", help="draw the paths (like Figs 4.3-4.5)")
    opt.set_defaults(func=_optimize)


def _result_dict(r: PathResult) -> dict[str, Any]:
    return {"depth": r.depth_m, "success": r.success, "c1": r.c1, "c2": r.c2, "k": r.k, "cost_j": r.cost_j,
            "iterations": r.iterations, "constraint_residual": r.constraint_residual, "message": r.message}


def _optimize(args: argparse.Namespace) -> int:
    if (args.max_force is None) != (args.tissue_stiffness is None):
        raise CliError("--max-force and --tissue-stiffness go together")
    profile = load_profile(args.profile)
    ei = profile.flexural_rigidity_nm2 if args.ei is None else args.ei
    n = round(args.depth / args.step)
    if n < 1 or abs(n * args.step - args.depth) > 1e-9:
        raise CliError(f"--step: {args.step} m does not divide --depth {args.depth} m into whole increments")
    increments = solve_thesis_increments(depth_max_m=args.depth, step_m=args.step, ei_nm2=ei)
    assess = eq_4_7_assessment(ei_nm2=ei, depth_m=args.depth)
    links = profile.geometry.link_lengths_m
    pmin, pmax = profile.limits.position_min[1:], profile.limits.position_max[1:]
    kappa = curvature_limit_from_joints(link_lengths_m=links,
                                        joint_max_rad=[min(abs(a), abs(b)) for a, b in zip(pmin, pmax)])
    k_bounds = k_bounds_from_links(links)
    best = solve_min_energy_path(depth_m=args.depth, lateral_offset_m=args.offset, ei_nm2=ei, k_bounds=k_bounds,
                                 max_curvature_per_m=kappa, max_tissue_force_n=args.max_force,
                                 tissue_stiffness_n_per_m=args.tissue_stiffness)
    payload = {
        "profile": profile.name,
        "EI": ei,
        "depth": args.depth,
        "thesis_method": [_result_dict(r) for r in increments],
        "eq_4_7": {"c1": THESIS_EQ_4_7[0], "c2": THESIS_EQ_4_7[1], "k": THESIS_EQ_4_7[2],
                   "constraint_residual": assess.residual_n_per_m, "ei_to_satisfy": assess.ei_to_satisfy_nm2,
                   "tip_deflection": assess.tip_deflection_m, "cost_j": assess.energy_j},
        "min_energy": dict(_result_dict(best), offset=args.offset, k_bounds=list(k_bounds),
                           max_curvature=kappa),
    }
    if args.plot:
        from .plots_path import plot_paths

        payload["plot"] = str(plot_paths(increments=increments, min_energy=best, out_path=args.plot))
    rows: list[tuple[object, ...]] = [(f"{r.depth_m:.3f}", r.c1, r.c2, r.k, r.cost_j, r.constraint_residual, r.iterations,
             "ok" if r.success else "FAILED") for r in increments]
    rows.append(("Eq 4.7", *THESIS_EQ_4_7, assess.energy_j, assess.residual_n_per_m, "-", "printed"))
    text = "\n".join([
        f"Thesis method (min Eq 4.6 s.t. Eq 4.5 at the tip, warm-started), EI = {ei:.6g} N m^2 ({profile.name}):",
        table(("depth m", "c1", "c2", "k", "U (J)", "Eq 4.5 resid", "iter", "status"), rows),
        f"Eq 4.5 is unchanged by scaling (c1, c2) and U scales with their square: the increments fall to the "
        f"straight needle. Eq 4.7 satisfies Eq 4.5 only for EI = {assess.ei_to_satisfy_nm2:.4g} N m^2; "
        f"its tip deflection is {1e3 * assess.tip_deflection_m:.4g} mm.",
        "",
        f"Min-energy path to y({args.depth:g} m) = {args.offset:g} m, k in [{k_bounds[0]:.4g}, {k_bounds[1]:.4g}] "
        f"rad/m, |kappa| <= {kappa:.4g} 1/m:",
        table(("c1", "c2", "k", "U (J)", "violation", "iter", "status"),
              [(best.c1, best.c2, best.k, best.cost_j, best.constraint_residual, best.iterations,
                "ok" if best.success else best.message)]),
    ] + ([f"plot: {payload['plot']}"] if args.plot else []))
    emit(payload, as_json=args.json, text=text)
    return 0 if best.success else 1
