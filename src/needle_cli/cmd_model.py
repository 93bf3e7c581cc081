"""``needle model``: forward and inverse kinematics and the dynamics terms of a rig profile.

Every subcommand prints a readable table, or with ``--json`` exactly one JSON
object on stdout, in SI units (m, rad, kg, N, N m). Bad input exits 2 with one
line on stderr; an unreachable IK target exits 1 (``{"error": ...}`` with
``--json``).
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

import numpy as np

from needle_core.dynamics import (
    DynamicsParams,
    coriolis_matrix,
    gravity_vector,
    inertia_matrix,
    kinetic_energy,
    potential_energy,
)
from needle_core.errors import UnreachableError
from needle_core.ik import IkResult, solve_ik, solve_ik_coupled
from needle_core.kinematics import check_q, forward_kinematics
from needle_core.profiles import RigProfile, load_profile

from .main import finite_float, nonneg_float
from .output import emit, fail, table

__all__ = ["register"]

_MOTION_MODULE = "needle_cli.cmd_model_motion"


def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add the ``model`` verb group (fk, ik, dynamics, plus any motion verbs) to ``sub``."""
    model = sub.add_parser("model", help="kinematics and dynamics of a rig profile")
    model_sub = model.add_subparsers(dest="model_verb", metavar="SUBCOMMAND")
    model_sub.required = True

    fk = model_sub.add_parser("fk", help="tip pose and joint positions for a configuration q")
    _common(fk)
    fk.add_argument("--q", nargs="+", type=finite_float, required=True, metavar="Q",
                    help="insertion (m) then theta2, theta3, ... (rad)")
    fk.set_defaults(func=_fk)

    ik = model_sub.add_parser("ik", help="joint configuration that puts the tip on a target")
    _common(ik)
    ik.add_argument("--target", nargs=2, type=finite_float, required=True, metavar=("X", "Y"),
                    help="tip target (m)")
    ik.add_argument("--heading", type=finite_float, default=None, metavar="H",
                    help="tip heading (rad); independent-joint profiles only")
    ik.set_defaults(func=_ik)

    dyn = model_sub.add_parser("dynamics", help="D(q), C(q, qd), G(q) and the rig's masses")
    _common(dyn)
    dyn.add_argument("--q", nargs="+", type=finite_float, required=True, metavar="Q",
                     help="insertion (m) then theta2, ... (rad)")
    dyn.add_argument("--qd", nargs="+", type=finite_float, required=True, metavar="QD",
                     help="insertion speed (m/s) then joint rates (rad/s)")
    dyn.add_argument("--gravity", type=nonneg_float, default=None, metavar="G",
                     help="gravity along -y (m/s^2); default the profile's gravity_mps2")
    dyn.set_defaults(func=_dynamics)

    try:
        motion = importlib.import_module(_MOTION_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name != _MOTION_MODULE:
            raise
    else:
        motion.register(model_sub)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="thesis4", metavar="P", help="profile name or .yaml path (default thesis4)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _tip_dict(tip: Any) -> dict[str, float]:
    return {"x": float(tip.x_m), "y": float(tip.y_m), "heading": float(tip.heading_rad)}


def _joint_rows(profile: RigProfile, q: np.ndarray) -> list[tuple[str, float, str]]:
    return [(name, float(v), "m" if i == 0 else "rad") for i, (name, v) in enumerate(zip(profile.joint_names, q))]


def _fk(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    q = check_q(args.q, profile.n_joints, field="--q")
    fk = forward_kinematics(profile.geometry.lengths_m, q)
    payload = {
        "profile": profile.name,
        "q": q,
        "tip": _tip_dict(fk.tip),
        "joints": fk.joints_m,
        "centres": fk.centres_m,
    }
    labels = ["base"] + [f"joint {n}" for n in profile.joint_names[1:]] + ["tip"]
    text = (
        f"{profile.name}: tip x = {fk.tip.x_m:.6g} m, y = {fk.tip.y_m:.6g} m, "
        f"heading = {fk.tip.heading_rad:.6g} rad\n"
        + table(("point", "x (m)", "y (m)"), [(lbl, float(p[0]), float(p[1])) for lbl, p in zip(labels, fk.joints_m)])
    )
    emit(payload, as_json=args.json, text=text)
    return 0


class _MechanismMissing(Exception):
    """needle_core.mechanism (another module's work) cannot be imported yet."""


def _mechanism(profile: RigProfile) -> Any:
    """The real bar mechanism, imported only when a coupled profile needs it."""
    try:
        mech_mod = importlib.import_module("needle_core.mechanism")
        return mech_mod.BarMechanism.from_profile(profile)
    except (ImportError, AttributeError) as exc:
        raise _MechanismMissing(
            f"{profile.name} is coupled and needs needle_core.mechanism.BarMechanism, which is not available ({exc})"
        ) from None


def _ik(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    target = (args.target[0], args.target[1])
    result: IkResult
    try:
        if profile.coupled:
            if args.heading is not None:
                return fail(f"{profile.name} has one swim-wave motor: --heading cannot be set", as_json=args.json)
            result = solve_ik_coupled(profile=profile, target_xy_m=target, mechanism=_mechanism(profile))
        else:
            result = solve_ik(profile=profile, target_xy_m=target, heading_rad=args.heading)
    except (UnreachableError, _MechanismMissing) as exc:
        return fail(str(exc), as_json=args.json)
    payload: dict[str, Any] = {
        "profile": profile.name,
        "q": result.q,
        "tip": _tip_dict(result.tip),
        "residual_m": result.residual_m,
        "iterations": result.iterations,
    }
    if result.motor_angle_rad is not None:
        payload["motor_angle_rad"] = result.motor_angle_rad
    rows = _joint_rows(profile, result.q)
    if result.motor_angle_rad is not None:
        rows.append(("swim motor", float(result.motor_angle_rad), "rad"))
    text = (
        f"{profile.name}: target ({target[0]:.6g}, {target[1]:.6g}) m reached within {result.residual_m:.3g} m\n"
        + table(("joint", "value", "unit"), rows)
    )
    emit(payload, as_json=args.json, text=text)
    return 0


def _dynamics(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    q = check_q(args.q, profile.n_joints, field="--q")
    qd = check_q(args.qd, profile.n_joints, field="--qd")
    params = DynamicsParams.from_profile(profile)
    if args.gravity is not None:
        params = DynamicsParams.build(
            lengths_m=params.lengths_m, masses_kg=params.masses_kg,
            inertias_kgm2=params.inertias_kgm2, gravity_mps2=args.gravity,
        )
    d = inertia_matrix(params, q)
    c = coriolis_matrix(params, q, qd)
    g = gravity_vector(params, q)
    payload = {
        "profile": profile.name,
        "D": d,
        "C": c,
        "G": g,
        "lengths": params.lengths_m,
        "masses": params.masses_kg,
        "inertias": params.inertias_kgm2,
        "gravity_mps2": params.gravity_mps2,
        "kinetic_energy_j": kinetic_energy(params, q, qd),
        "potential_energy_j": potential_energy(params, q),
    }
    names = profile.joint_names
    body = ["carrier"] + [f"link {i + 1}" for i in range(profile.n_revolute)]
    inertias: list[Any] = ["-"] + [float(v) for v in params.inertias_kgm2]
    text = "\n\n".join(
        (
            table(("body", "length (m)", "mass (kg)", "I (kg m^2)"),
                  [(b, float(ln), float(m), i) for b, ln, m, i in zip(body, params.lengths_m, params.masses_kg, inertias)]),
            "D(q) (kg, kg m, kg m^2)\n" + table(("",) + names, [(n,) + tuple(float(v) for v in row) for n, row in zip(names, d)]),
            "C(q, qd) (C qd in N, N m)\n" + table(("",) + names, [(n,) + tuple(float(v) for v in row) for n, row in zip(names, c)]),
            "G(q) (N, N m)\n" + table(("joint", "G"), [(n, float(v)) for n, v in zip(names, g)]),
        )
    )
    emit(payload, as_json=args.json, text=text)
    return 0
