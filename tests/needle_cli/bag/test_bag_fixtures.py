"""The committed fixture bag is what tools/make_fixtures.py writes today."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from needle_cli.bag.reading import bag_info, read_raw

ROOT = Path(__file__).resolve().parents[3]
COMMITTED = ROOT / "tests" / "fixtures" / "bags" / "synthetic_run"


def test_regenerated_fixture_has_the_committed_messages(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("make_fixtures", ROOT / "tools" / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    fresh = module.synthetic_run(tmp_path / "synthetic_run")
    assert [tuple(m) for m in read_raw(fresh)] == [tuple(m) for m in read_raw(COMMITTED)]
    size = sum(f.stat().st_size for f in COMMITTED.iterdir())
    assert size < 300_000 and bag_info(COMMITTED).consistent
