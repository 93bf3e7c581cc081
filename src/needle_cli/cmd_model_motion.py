"""``needle model trajectory | wave | energy``: Eq 3.7 cubics, Eq 4.1 and Eq 4.6.

Added to the ``model`` group by ``cmd_model.register``. Each verb parses, calls
one needle_core function and prints a table, or one JSON object with ``--json``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from needle_core.energy import bending_energy
from needle_core.profiles import load_profile
from needle_core.trajectory import rest_to_rest
from needle_core.wave import APPENDIX_A_RESOLUTION, APPENDIX_A_WAVELENGTH_M, TravellingWave

from .main import finite_float, nonneg_float, positive_float
from .output import CliError, emit, table

__all__ = ["register"]


def register(model_sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add ``trajectory``, ``wave`` and ``energy`` to the ``model`` group's subparsers."""
    tr = model_sub.add_parser("trajectory", help="Eq 3.7 rest-to-rest cubic from q = 0 at one time")
    tr.add_argument("--profile", default="thesis4", metavar="P", help="profile name or .yaml path (default thesis4)")
    tr.add_argument("--qf", nargs="+", type=finite_float, required=True, metavar="Q",
                    help="end positions: insertion (m) then theta2, ... (rad)")
    tr.add_argument("--tf", type=positive_float, required=True, metavar="T", help="duration (s)")
    tr.add_argument("--t", type=nonneg_float, required=True, metavar="t", help="sample time (s)")
    tr.add_argument("--json", action="store_true", help="print one JSON object")
    tr.set_defaults(func=_trajectory)

    wv = model_sub.add_parser("wave", help="Eq 4.1 travelling wave y and dy/dt (Appendix A defaults)")
    wv.add_argument("--x", nargs="+", type=finite_float, required=True, metavar="X", help="positions along the needle (m)")
    wv.add_argument("--t", type=nonneg_float, required=True, metavar="T", help="time (s)")
    wv.add_argument("--lam", type=positive_float, default=APPENDIX_A_WAVELENGTH_M, metavar="L",
                    help=f"wavelength (m, default {APPENDIX_A_WAVELENGTH_M})")
    wv.add_argument("--M", type=positive_float, default=APPENDIX_A_RESOLUTION, metavar="M",
                    help=f"resolution M, w = 2 pi / M (default {APPENDIX_A_RESOLUTION:g})")
    wv.add_argument("--c1", type=finite_float, default=1.0, metavar="C1", help="linear amplitude (default 1)")
    wv.add_argument("--c2", type=finite_float, default=1.0, metavar="C2", help="quadratic amplitude, 1/m (default 1)")
    wv.add_argument("--json", action="store_true", help="print one JSON object")
    wv.set_defaults(func=_wave)

    en = model_sub.add_parser("energy", help="Eq 4.6 bending energy EI/2 int_0^D y''^2 dx of Eq 4.2's path")
    en.add_argument("--c1", type=finite_float, required=True, metavar="C1")
    en.add_argument("--c2", type=finite_float, required=True, metavar="C2", help="1/m")
    en.add_argument("--k", type=finite_float, required=True, metavar="K", help="wave number (rad/m)")
    en.add_argument("--depth", type=positive_float, required=True, metavar="D", help="depth D (m)")
    en.add_argument("--EI", dest="ei", type=positive_float, default=None, metavar="EI",
                    help="flexural rigidity (N m^2); default the profile's")
    en.add_argument("--profile", default="prototype", metavar="P", help="profile for EI (default prototype)")
    en.add_argument("--json", action="store_true", help="print one JSON object")
    en.set_defaults(func=_energy)


def _trajectory(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    qf = np.asarray(args.qf, dtype=np.float64)
    if qf.shape[0] != profile.n_joints:
        raise CliError(
            f"--qf: got {qf.shape[0]} values, profile {profile.name} has {profile.n_joints} joints "
            f"({', '.join(profile.joint_names)})"
        )
    traj = rest_to_rest(q0=np.zeros_like(qf), qf=qf, tf_s=args.tf)
    s = traj.sample(args.t)
    payload = {"profile": profile.name, "t": args.t, "tf": args.tf, "names": profile.joint_names,
               "q": s.q, "qd": s.qd, "qdd": s.qdd}
    rows = [(n, float(a), float(b), float(c), "m" if i == 0 else "rad")
            for i, (n, a, b, c) in enumerate(zip(profile.joint_names, s.q, s.qd, s.qdd))]
    text = f"{profile.name}: rest-to-rest cubic (Eq 3.7), tf = {args.tf:g} s, t = {args.t:g} s\n" + table(
        ("joint", "q", "qd (/s)", "qdd (/s^2)", "unit"), rows)
    emit(payload, as_json=args.json, text=text)
    return 0


def _wave(args: argparse.Namespace) -> int:
    wave = TravellingWave(c1=args.c1, c2=args.c2, wavelength_m=args.lam, resolution=args.M)
    x = np.asarray(args.x, dtype=np.float64)
    y, dydt = wave.y(x, args.t), wave.dydt(x, args.t)
    payload = {"x": x, "t": args.t, "k": wave.k_per_m, "w": wave.w_rad_per_s, "y": y, "dydt": dydt}
    text = (f"y = ({args.c1:g} x + {args.c2:g} x^2) sin({wave.k_per_m:.6g} x + {wave.w_rad_per_s:.6g} t), "
            f"t = {args.t:g} s\n" + table(("x (m)", "y (m)", "dy/dt (m/s)"),
                                          [(float(a), float(b), float(c)) for a, b, c in zip(x, y, dydt)]))
    emit(payload, as_json=args.json, text=text)
    return 0


def _energy(args: argparse.Namespace) -> int:
    if args.ei is None:
        profile = load_profile(args.profile)
        ei, source = profile.flexural_rigidity_nm2, f"profile {profile.name}"
    else:
        ei, source = args.ei, "--EI"
    u = bending_energy(c1=args.c1, c2=args.c2, k=args.k, depth_m=args.depth, ei_nm2=ei)
    if not math.isfinite(u):
        raise CliError(f"energy: not finite for c1={args.c1}, c2={args.c2}, k={args.k}")
    payload = {"energy": u, "EI": ei, "c1": args.c1, "c2": args.c2, "k": args.k, "depth": args.depth}
    text = (f"U = EI/2 int_0^D y''^2 dx for y = ({args.c1:g} x + {args.c2:g} x^2) sin({args.k:g} x)\n"
            + table(("quantity", "value", "unit"),
                    [("EI", float(ei), f"N m^2 ({source})"), ("depth", float(args.depth), "m"),
                     ("energy", float(u), "J")]))
    emit(payload, as_json=args.json, text=text)
    return 0
