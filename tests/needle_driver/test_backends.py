"""Backends: the registry, the real hardware libraries' failure at open, and the call order and
samples handed to nidaqmx / gpiod, recorded by stand-ins for the libraries (no device exists here).

The stand-ins only record calls; what they record is checked against the waveform
rules (20 us pulses at 100 kHz are 2 samples) and the thesis's LabVIEW order.
"""

from __future__ import annotations

import sys
import threading
import types

import numpy as np
import pytest

from needle_core.profiles import load_profile
from needle_driver.backends import BACKENDS, BackendOptions, OutgoingChunk, make_backend
from needle_driver.backends.gpiod_backend import GPIOD_MIN_STEP_SPACING_S
from needle_driver.errors import BackendError

PROFILE = load_profile("prototype")
RULES = {"stage": PROFILE.stage.timing, "swim": PROFILE.swim.timing}


def options(**kw) -> BackendOptions:
    return BackendOptions(rules=RULES, pulse_width_s=2e-5, **kw)


def chunk(motor="stage", *, start, offsets, dirs=None, seq=0) -> OutgoingChunk:
    off = np.asarray(offsets, dtype=np.float64)
    d = np.ones(off.size, dtype=np.int8) if dirs is None else np.asarray(dirs, dtype=np.int8)
    return OutgoingChunk(motor, 1, seq, False, start, off, d, 0, int(d.sum()), 2e-5, RULES[motor])


def test_registry_names_and_unknown_backend():
    assert set(BACKENDS) == {"sim", "daqmx", "gpiod"}
    with pytest.raises(BackendError, match="backend: got 'serial', expected one of sim, daqmx, gpiod"):
        make_backend("serial", options())


@pytest.mark.parametrize("name,fragment", [("daqmx", "NI-DAQmx"), ("gpiod", "gpiod")])
def test_real_library_without_device_fails_at_open_with_the_reason(name, fragment):
    # Whatever is installed here (library present without device, or library absent), open() raises
    # BackendError naming the backend and what is missing; constructing never touches the library.
    backend = make_backend(name, options())
    with pytest.raises(BackendError) as err:
        backend.open()
    assert f"backend '{name}'" in str(err.value) and fragment in str(err.value)


def test_sim_backend_needs_its_publishers():
    with pytest.raises(BackendError, match="no step-pulse publisher"):
        make_backend("sim", options()).open()


# ------------------------------------------------------------------ nidaqmx stand-in


class _Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.writes: dict[str, list[np.ndarray]] = {}


def _fake_nidaqmx(rec: _Recorder) -> dict[str, types.ModuleType]:
    consts = types.ModuleType("nidaqmx.constants")
    consts.LineGrouping = types.SimpleNamespace(CHAN_PER_LINE="CHAN_PER_LINE")
    consts.AcquisitionType = types.SimpleNamespace(CONTINUOUS="CONTINUOUS")
    consts.RegenerationMode = types.SimpleNamespace(DONT_ALLOW_REGENERATION="DONT_ALLOW_REGENERATION")
    errors = types.ModuleType("nidaqmx.errors")

    class Error(Exception):
        pass

    errors.Error = Error
    mod = types.ModuleType("nidaqmx")

    class Task:
        def __init__(self, name=""):
            self.name = name
            rec.calls.append(("Task", name))
            rec.writes[name] = []
            task = self

            class Chans:
                def add_do_chan(self, lines, line_grouping=None):
                    rec.calls.append(("add_do_chan", task.name, lines, line_grouping))

            class Timing:
                def cfg_samp_clk_timing(self, rate, sample_mode=None, samps_per_chan=None):
                    rec.calls.append(("cfg_samp_clk_timing", task.name, rate, sample_mode))

            class Stream:
                def __setattr__(self, k, v):
                    rec.calls.append(("out_stream", task.name, k, v))

            self.do_channels, self.timing, self.out_stream = Chans(), Timing(), Stream()

        def start(self):
            rec.calls.append(("start", self.name))

        def write(self, data, auto_start=False):
            rec.calls.append(("write", self.name, len(data[0])))
            rec.writes[self.name].append(np.array(data, dtype=np.uint8))

        def stop(self):
            rec.calls.append(("stop", self.name))

        def close(self):
            rec.calls.append(("close", self.name))

    mod.Task = Task
    return {"nidaqmx": mod, "nidaqmx.constants": consts, "nidaqmx.errors": errors}


def test_daqmx_follows_create_timing_start_write_clear_and_writes_the_rendered_samples(monkeypatch):
    rec = _Recorder()
    for k, v in _fake_nidaqmx(rec).items():
        monkeypatch.setitem(sys.modules, k, v)
    b = make_backend("daqmx", options(device="Dev7", pad_ahead_s=0.001))
    b.open()
    b.start(10.0)
    # Steps at 10.002 s and 10.003 s: samples 200 and 300 at 100 kHz, 2 samples high each.
    b.send(chunk(start=10.002, offsets=[0.0, 0.001]))
    b.service(10.0025)  # idle padding up to now + 1 ms, i.e. to sample 350
    b.abort(10.004, 1)
    b.close()
    stage = [c for c in rec.calls if len(c) > 1 and c[1] == "needle_stage"]
    kinds = [c[0] for c in stage]
    assert kinds[:4] == ["Task", "add_do_chan", "cfg_samp_clk_timing", "out_stream"]
    assert stage[1][2] == "Dev7/port0/line0,Dev7/port0/line1" and stage[1][3] == "CHAN_PER_LINE"
    assert stage[2][2] == 100_000.0 and stage[2][3] == "CONTINUOUS"
    # Primed with 1 ms of idle samples before start (a buffered task cannot start empty), then writes.
    assert kinds[4:7] == ["write", "start", "write"] and stage[4][2] == 100
    assert kinds[-1] == "close" and "stop" in kinds
    w = rec.writes["needle_stage"]
    block = w[1]
    step = np.zeros(303 - 100, dtype=np.uint8)
    step[[100, 101, 200, 201]] = 1  # samples 200, 201, 300, 301 relative to the block start at 100
    np.testing.assert_array_equal(block[0], step)
    np.testing.assert_array_equal(block[1], np.ones(203, dtype=np.uint8))
    assert w[2].shape[1] == 350 - 303  # the idle padding
    assert not w[2][0].any()


def test_daqmx_refuses_a_chunk_whose_deadline_passed(monkeypatch):
    rec = _Recorder()
    for k, v in _fake_nidaqmx(rec).items():
        monkeypatch.setitem(sys.modules, k, v)
    b = make_backend("daqmx", options(pad_ahead_s=0.05))
    b.open()
    b.start(0.0)  # 50 ms already primed: a step at 10 ms can no longer be written
    with pytest.raises(BackendError, match="deadline has passed"):
        b.check(chunk(start=0.01, offsets=[0.0]))


# ------------------------------------------------------------------ gpiod stand-in


def _fake_gpiod(log: list, done: threading.Event, expect: int) -> dict[str, types.ModuleType]:
    line = types.ModuleType("gpiod.line")
    line.Value = types.SimpleNamespace(ACTIVE=1, INACTIVE=0)
    line.Direction = types.SimpleNamespace(OUTPUT="OUTPUT")
    mod = types.ModuleType("gpiod")

    class Request:
        def set_values(self, values):
            log.append(dict(values))
            if len(log) >= expect:
                done.set()

        def release(self):
            log.append("released")

    def request_lines(path, consumer=None, config=None):
        log.append(("request_lines", path, consumer, tuple(config)))
        return Request()

    mod.request_lines = request_lines
    mod.LineSettings = lambda direction=None, output_value=None: (direction, output_value)
    return {"gpiod": mod, "gpiod.line": line}


def test_gpiod_requests_lines_plays_edges_in_order_and_states_its_bound(monkeypatch):
    log: list = []
    done = threading.Event()
    # request + 4 edges (rise, fall of each of two pulses) + ...
    for k, v in _fake_gpiod(log, done, expect=5).items():
        monkeypatch.setitem(sys.modules, k, v)
    b = make_backend("gpiod", options(device="/dev/gpiochip3"))
    b.open()
    assert log[0] == ("request_lines", "/dev/gpiochip3", "needle_driver", ((17, 27, 22, 23),))
    import time

    now = time.perf_counter()
    b.start(now)
    with pytest.raises(BackendError, match=r"user-space GPIO needs >= 250 us"):
        b.check(chunk(start=now + 0.05, offsets=[0.0, 0.5 * GPIOD_MIN_STEP_SPACING_S]))
    b.send(chunk(start=now + 0.02, offsets=[0.0, 0.001]))
    assert done.wait(5.0)
    b.close()
    edges = [e for e in log[1:] if isinstance(e, dict)]
    # Stage step line 17 high, low, high, low; dir line 27 held forward (1).
    assert [e[17] for e in edges[:4]] == [1, 0, 1, 0]
    assert all(e[27] == 1 for e in edges[:4])
    assert log[-1] == "released"


def test_gpiod_refuses_pulses_shorter_than_user_space_can_hold(monkeypatch):
    log: list = []
    for k, v in _fake_gpiod(log, threading.Event(), expect=99).items():
        monkeypatch.setitem(sys.modules, k, v)
    b = make_backend("gpiod", BackendOptions(rules=RULES, pulse_width_s=5e-6))
    with pytest.raises(BackendError, match="below the user-space bound"):
        b.open()
