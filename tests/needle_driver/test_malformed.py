"""Every malformed JointTrajectory of tests/needle_driver/malformed.py, through the driver's
conversion and core (no ROS graph): each is rejected with its specific message, counted,
and the core keeps accepting a valid trajectory afterwards."""

from __future__ import annotations

import pytest

from needle_core.profiles import load_profile
from needle_driver.backends import BackendOptions, make_backend
from needle_driver.conversions import start_from_msg, trajectory_from_msg
from needle_driver.core import DriverConfig, DriverCore

from malformed import CASES, valid

PROFILE = load_profile("prototype")


def _core() -> tuple[DriverCore, list]:
    sent: list = []
    options = BackendOptions(rules={"stage": PROFILE.stage.timing, "swim": PROFILE.swim.timing}, pulse_width_s=2e-5,
                             publish_chunk=sent.append, publish_abort=lambda at, tid: None)
    core = DriverCore(config=DriverConfig(), backend=make_backend("sim", options), profile=PROFILE)
    core.open()
    core.start(0.0)
    return core, sent


def test_there_are_at_least_thirty_kinds():
    assert len(CASES) >= 30


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_rejected_with_a_specific_message(case):
    core, sent = _core()
    msg = case.build()
    r = core.submit(trajectory_from_msg(msg), now_s=0.0, start_s=start_from_msg(msg))
    assert not r.accepted
    assert case.matches(r.message), r.message
    assert core.status().rejected == 1 and core.status().last_rejection == r.message
    core.tick(1.0)
    assert sent == []  # nothing reaches the backend


def test_all_in_a_row_then_a_valid_one():
    core, sent = _core()
    for case in CASES:
        assert not core.submit(trajectory_from_msg(case.build()), now_s=0.0).accepted
    assert core.status().rejected == len(CASES)
    r = core.submit(trajectory_from_msg(valid()), now_s=0.0)
    assert r.accepted, r.message
    core.tick(0.5)
    assert sent
