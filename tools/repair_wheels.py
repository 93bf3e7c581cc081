"""Repair the ROS 2 wheels' exported CMake files after install.

The wheels were built in a manylinux container and their exported targets name
that machine's Python (``/opt/python/cp311-cp311/include/python3.11`` and its
numpy include directory). CMake refuses imported targets with non-existent
include paths, so ``colcon build`` of an interface package fails until those
two paths point at this venv's Python headers and numpy.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def main() -> int:
    prefix = Path(sys.prefix)
    py_include = sysconfig.get_paths()["include"]
    np_include = numpy.get_include()
    changed = 0
    for path in (prefix / "share").glob("*/cmake/*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        if BUILD_PY_INCLUDE not in text and BUILD_NUMPY_INCLUDE not in text:
            continue
        text = text.replace(BUILD_NUMPY_INCLUDE, np_include).replace(BUILD_PY_INCLUDE, py_include)
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        changed += 1
    print(f"repair_wheels: rewrote {changed} CMake files to {py_include} and {np_include}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
