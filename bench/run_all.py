"""Run every benchmark in bench/ and publish the figures.

Each ``bench/bench_<area>.py`` exposes ``run() -> dict``; every figure in it is
measured against a baseline run in the same process, so the ratios hold on
any machine. This writes bench/results.json (with the machine named) and the
table between the bench markers in README.md.

    make bench                 # all
    .venv/bin/python bench/run_all.py steps path   # some
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def machine() -> dict[str, Any]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
    }


def flatten(prefix: str, value: Any, out: list[tuple[str, Any]]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out.append((prefix, value))


def fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(fmt(x) for x in v[:6]) + (" ..." if len(v) > 6 else "")
    return str(v)


def render(results: dict[str, Any]) -> str:
    m = results["machine"]
    lines = [
        f"Measured by `make bench` on {m['cpu'] or 'unknown CPU'} ({m['cores']} cores), "
        f"Python {m['python']}, {m['date_utc']} UTC. Raw figures: `bench/results.json`.",
        "",
        "| benchmark | figure | value |",
        "|---|---|---|",
    ]
    for area, figures in results["benchmarks"].items():
        rows: list[tuple[str, Any]] = []
        flatten("", figures, rows)
        for key, value in rows:
            lines.append(f"| {area} | {key} | {fmt(value)} |")
    return "\n".join(lines)


def update_readme(table: str) -> None:
    readme = ROOT / "README.md"
    text = readme.read_text(encoding="utf-8")
    if START not in text or END not in text:
        return
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{START}\n{table}\n{END}{tail}", encoding="utf-8")


def main(argv: list[str]) -> int:
    wanted = set(argv)
    results: dict[str, Any] = {"machine": machine(), "benchmarks": {}}
    previous = ROOT / "bench" / "results.json"
    if wanted and previous.exists():
        results["benchmarks"] = json.loads(previous.read_text()).get("benchmarks", {})
    failed = 0
    # Shared memory that killed processes left behind slows Fast DDS participants down (needle_cli.shm_clean).
    from needle_cli.shm_clean import clean_stale

    print(f"fastdds shm: {clean_stale().summary()}")
    for path in sorted(HERE.glob("bench_*.py")):
        area = path.stem.removeprefix("bench_")
        if wanted and area not in wanted:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec and spec.loader
        mod = importlib.util.module_from_spec(spec)
        sys.path.insert(0, str(HERE))
        t0 = time.perf_counter()
        try:
            spec.loader.exec_module(mod)
            figures = mod.run()
        except Exception:  # a broken benchmark is reported, the others still run
            traceback.print_exc()
            figures = {"error": "failed; see the output of make bench"}
            failed += 1
        print(f"bench {area}: {time.perf_counter() - t0:.1f} s")
        results["benchmarks"][area] = figures
    previous.write_text(json.dumps(results, indent=2, default=str) + "\n")
    table = render(results)
    print(table)
    update_readme(table)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
