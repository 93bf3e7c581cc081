"""Entry point of the ``needle`` command.

Each verb group lives in its own ``cmd_*`` module exposing
``register(subparsers)``; a verb's handler takes the parsed arguments and
returns the exit status. Bad input exits 2 with one line, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from typing import Sequence

from needle_core.errors import NeedleError

from .output import CliError

__all__ = ["main", "build_parser", "finite_float", "nonneg_float", "positive_float"]

# Verb modules, in the order they appear in --help. A module that is missing is
# skipped so that the core verbs work before the ROS workspace is built.
_VERB_MODULES = (
    "needle_cli.cmd_model",
    "needle_cli.cmd_path",
    "needle_cli.cmd_sim",
    "needle_cli.cmd_graph",
    "needle_cli.cmd_bag",
    "needle_cli.cmd_experiment",
    "needle_cli.cmd_demo",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> "NoReturn":  # type: ignore[name-defined]  # noqa: F821
        sys.stderr.write(f"needle {self.prog.split(' ', 1)[-1] if ' ' in self.prog else ''}: {message}\n".replace("  ", " "))
        raise SystemExit(2)


def finite_float(text: str) -> float:
    """argparse type: a finite float (NaN and infinities rejected)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return v


def nonneg_float(text: str) -> float:
    v = finite_float(text)
    if v < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative (must be >= 0)")
    return v


def positive_float(text: str) -> float:
    v = finite_float(text)
    if v <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="needle", description="The active-needle rig: model, plan, drive, simulate, record.")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True
    for name in _VERB_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (CliError, NeedleError) as exc:
        sys.stderr.write(f"needle {args.verb}: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
