"""The core's shape: ROS-free, and only numpy, scipy and PyYAML from outside the stdlib."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "src" / "needle_core"
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "yaml"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_core_imports_only_numpy_scipy_and_yaml() -> None:
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    offenders = {}
    for path in CORE.rglob("*.py"):
        extra = _imports(path) - stdlib - ALLOWED_THIRD_PARTY - {"needle_core"}
        if extra:
            offenders[str(path.relative_to(CORE))] = sorted(extra)
    assert offenders == {}


def test_importing_every_core_module_leaves_rclpy_out() -> None:
    modules = sorted(
        "needle_core." + ".".join(p.relative_to(CORE).with_suffix("").parts)
        for p in CORE.rglob("*.py")
        if p.name != "__init__.py"
    )
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'rosbags')]\n"
        "print(len(sys.modules)); assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=CORE.parents[1])
    assert res.returncode == 0, res.stderr[-2000:]
