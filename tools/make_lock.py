"""Print requirements.lock from the running venv: every real distribution, pinned.

The ROS wheels also register egg-info entries under their ROS package names
(``rclpy``, ``std_msgs`` ...) that are not PyPI distributions; only dist-info
metadata (what pip installed) is listed, minus pip, setuptools and the project.
"""

from __future__ import annotations

import importlib.metadata as md

SKIP = {"pip", "setuptools", "wheel", "needle-rig"}


def main() -> None:
    pins = set()
    for dist in md.distributions():
        path = getattr(dist, "_path", None)
        if path is None or not str(path).endswith(".dist-info"):
            continue
        name = (dist.metadata["Name"] or "").strip()
        if not name or name.lower() in SKIP:
            continue
        pins.add(f"{name}=={dist.version.strip()}")
    print("# Exact versions of every ROS wheel, colcon extension and Python dependency.")
    print("# Regenerate with: make lock (from a venv that works).")
    for pin in sorted(pins, key=str.lower):
        print(pin)


if __name__ == "__main__":
    main()
