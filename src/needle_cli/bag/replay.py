"""``needle replay``: feed one node its recorded inputs on sim time and compare
what it publishes with what it published when the bag was recorded.

The node under test is started here, from ``<prefix>/lib/<package>/<exe>``,
with ``use_sim_time:=true`` and the parameters it ran with (stored in the bag
by the recorder; ``params`` override them), on a private ROS domain. Then:

1. configure and activate it if it is a lifecycle node, wait until it
   subscribes to every input topic and ``/clock`` (publisher matched), and subscribe to its outputs once it publishes them (subscription matched);
2. publish the recorded inputs, raw CDR bytes, in recorded order, at the
   recorded intervals (scaled by ``rate``); after each one wait until the
   node's process is idle (:mod:`.idle`: a clock tick cannot be acknowledged
   otherwise) and until it has produced as many outputs as it had in the
   recording by then (its outputs are the acknowledgement; see
   :mod:`.replay_plan`);
3. wait for the last expected output, then until no further output arrives for
   ``settle_s`` (so extra outputs are caught), stop the node, and compare the
   outputs topic by topic with :func:`.compare.compare_streams`.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping

from .compare import StreamComparison, Tolerances, compare_streams
from .idle import wait_idle
from .reading import custom_data, read_raw
from .replay_plan import CLOCK_TOPIC, NODE_SPECS, NodeSpec, ReplayPlan, plan_replay
from .types import typestore

__all__ = ["NODE_SPECS", "NodeSpec", "ReplayError", "ReplayResult", "replay", "compare_replays", "allocate_domain_id"]

_LOCK_DIR = Path(tempfile.gettempdir()) / "needle-ros-domains"  # shared with tests/rosutil.py


class ReplayError(Exception):
    """The replay could not run (no inputs, the node did not come up or died)."""


def allocate_domain_id(first: int = 20, last: int = 200) -> tuple[int, Any]:
    """Reserve a ROS domain id no other replay or test graph on this machine holds.

    Returns the id and the open lock file; closing the file releases the id.
    """
    _LOCK_DIR.mkdir(exist_ok=True)
    start = first + (os.getpid() * 104729) % (last - first)
    for k in range(last - first):
        did = first + (start - first + k) % (last - first)
        fh = open(_LOCK_DIR / f"{did}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        return did, fh
    raise ReplayError("no free ROS domain id")


@dataclass(frozen=True)
class ReplayResult:
    """The outcome of one replay."""

    node: str
    n_inputs: int
    comparisons: tuple[StreamComparison, ...]
    skipped_before_first_input: int
    waits_timed_out: tuple[str, ...]
    params: Mapping[str, Any]
    node_exit: int | None
    replayed: Mapping[str, tuple[str, tuple[bytes, ...]]] = field(default_factory=dict)  # topic -> (type, CDR)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.comparisons)

    def summary(self) -> str:
        verdict = "outputs match the recording" if self.ok else "OUTPUTS DIFFER from the recording"
        text = f"replay of {self.node}: {self.n_inputs} inputs fed; {verdict}"
        if self.skipped_before_first_input:
            text += f"\n({self.skipped_before_first_input} recorded outputs before the first input not compared)"
        for line in self.waits_timed_out:
            text += f"\nwait timed out: {line}"
        return text

    def as_dict(self) -> dict[str, Any]:
        return {
            "node": self.node,
            "ok": self.ok,
            "inputs": self.n_inputs,
            "skipped_before_first_input": self.skipped_before_first_input,
            "waits_timed_out": list(self.waits_timed_out),
            "params": dict(self.params),
            "topics": [
                {
                    "topic": c.topic,
                    "ok": c.ok,
                    "recorded": c.n_recorded,
                    "replayed": c.n_replayed,
                    "bit_identical": c.n_identical_bytes,
                    "differences": [
                        {"message": k, "field": d.path, "recorded": d.recorded, "replayed": d.replayed, "tolerance": d.tolerance}
                        for k, diffs in c.mismatches
                        for d in diffs
                    ],
                }
                for c in self.comparisons
            ],
        }


def _param_text(v: Any) -> str:
    """A parameter value as rcl's ``-p name:=value`` (YAML) reads it back with its type."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        text = repr(v)
        mantissa, e, exponent = text.partition("e")
        if e and "." not in mantissa:
            text = f"{mantissa}.0e{exponent}"  # YAML reads 2e-05 as a string, 2.0e-05 as a float
        return text
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_param_text(x) for x in v) + "]"
    return "'" + str(v).replace("'", "''") + "'"


def node_command(spec: NodeSpec, params: Mapping[str, Any], *, executable: Path | None = None) -> list[str]:
    """The argv that starts the node under test on sim time."""
    exe = executable or Path(sys.prefix) / "lib" / spec.package / spec.executable
    argv = [sys.executable, str(exe)] if str(exe).endswith(".py") else [str(exe)]
    argv += ["--ros-args", "-r", f"__node:={spec.name}"]
    for k, v in {**params, "use_sim_time": True}.items():
        argv += ["-p", f"{k}:={_param_text(v)}"]
    return argv


def recorded_params(bag: Path, node_name: str) -> dict[str, Any]:
    """The parameters the recorder captured for ``node_name`` (``use_sim_time`` dropped)."""
    text = custom_data(bag).get(f"needle.params./{node_name.lstrip('/')}")
    params = dict(json.loads(text)) if text else {}
    params.pop("use_sim_time", None)
    return params


def replay(
    bag: Path | str,
    *,
    spec: NodeSpec,
    tolerances: Tolerances | None = None,
    params: Mapping[str, Any] | None = None,
    rate: float = 1.0,
    timeout_s: float = 20.0,
    settle_s: float = 0.3,
    clock_hz: float = 100.0,
    executable: Path | None = None,
    log: Callable[[str], object] = lambda line: sys.stderr.write(line + "\n"),
) -> ReplayResult:
    """Replay ``bag`` into the node of ``spec`` and compare its outputs (see module doc)."""
    bag = Path(bag)
    tolerances = tolerances or spec.tolerances
    plan = plan_replay(read_raw(bag), spec=spec, clock_hz=clock_hz)
    if not any(e.topic != CLOCK_TOPIC for e in plan.events):
        raise ReplayError(f"{bag}: no messages on {', '.join(spec.inputs)}: nothing to replay into {spec.name}")
    merged = {**recorded_params(bag, spec.name), **(params or {})}
    domain, lock = allocate_domain_id()
    with lock, tempfile.TemporaryFile() as node_log:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
        proc = subprocess.Popen(node_command(spec, merged, executable=executable), env=env,
                                stdout=node_log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            got, timeouts = _drive(plan, spec=spec, domain=domain, proc=proc, node_log=node_log,
                                   rate=rate, timeout_s=timeout_s, settle_s=settle_s, log=log)
        finally:
            exit_code = _stop(proc)
    store = typestore()
    comparisons: list[StreamComparison] = []
    for topic in spec.outputs:
        msgtype, replayed = got[topic]
        rec = [(m.data, store.deserialize_cdr(m.data, m.msgtype)) for m in plan.expected[topic]]
        rep = [(b, store.deserialize_cdr(b, msgtype)) for b in replayed]
        comparisons += _compare_topic(topic, rec, rep, key=spec.stream_keys.get(topic), tolerances=tolerances)
    return ReplayResult(spec.name, len(plan.events), tuple(comparisons), plan.skipped_before_first_input,
                        tuple(timeouts), merged, exit_code,
                        {t: (mt, tuple(bs)) for t, (mt, bs) in got.items()})


def _compare_topic(
    topic: str,
    rec: list[tuple[bytes, Any]],
    rep: list[tuple[bytes, Any]],
    *,
    key: str | None,
    tolerances: Tolerances,
) -> list[StreamComparison]:
    """One comparison per topic, or per stream of it when it has a stream key."""
    if key is None:
        return [compare_streams(topic, rec, rep, tolerances=tolerances, canonical=_canonical)]
    values = sorted({str(getattr(m, key)) for _b, m in rec + rep})
    tol = tolerances
    out = []
    for v in values:
        name = f"{topic}[{key}={v}]"
        if topic in tolerances.exact_topics:
            tol = replace(tolerances, exact_topics=tolerances.exact_topics | {name})
        out.append(compare_streams(name, _pick(rec, key, v), _pick(rep, key, v), tolerances=tol, canonical=_canonical))
    return out


def _decode(store: Any, blobs: tuple[bytes, ...], msgtype: str) -> list[tuple[bytes, Any]]:
    return [(x, store.deserialize_cdr(x, msgtype)) for x in blobs]


def _pick(pairs: list[tuple[bytes, Any]], key: str, value: str) -> list[tuple[bytes, Any]]:
    return [p for p in pairs if str(getattr(p[1], key)) == value]


def _canonical(msg: Any) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def compare_replays(first: ReplayResult, second: ReplayResult) -> tuple[StreamComparison, ...]:
    """Two replays of one bag, compared bit for bit (replay determinism): the
    check that holds even for a bag recorded on wall time, where the node's
    stamps cannot equal the recorded ones."""
    store = typestore()
    out = []
    for topic, (msgtype, a) in first.replayed.items():
        _, b = second.replayed.get(topic, (msgtype, ()))
        out.append(compare_streams(topic, _decode(store, a, msgtype), _decode(store, b, msgtype), canonical=_canonical,
                                   tolerances=Tolerances(abs_tol=0.0, rel_tol=0.0, exact_topics=frozenset({topic}))))
    return tuple(out)


def _stop(proc: subprocess.Popen[bytes]) -> int | None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=5)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    return proc.wait(timeout=5)


def _drive(
    plan: ReplayPlan,
    *,
    spec: NodeSpec,
    domain: int,
    proc: subprocess.Popen[bytes],
    node_log: Any,
    rate: float,
    timeout_s: float,
    settle_s: float,
    log: Callable[[str], object],
) -> tuple[dict[str, tuple[str, list[bytes]]], list[str]]:
    from .replay_node import ReplayFeeder

    def check_alive() -> None:
        if proc.poll() is not None:
            node_log.seek(0)
            tail = node_log.read().decode(errors="replace")[-3000:]
            raise ReplayError(f"{spec.name} exited with status {proc.returncode} during replay:\n{tail}")

    types = {e.topic: e.msgtype for e in plan.events}
    with ReplayFeeder(domain_id=domain, input_types=types, output_topics=spec.outputs,
                      not_outputs=spec.not_outputs, answers_link=spec.answers_link) as feeder:
        # A lifecycle node may create its subscriptions in on_configure: activate first.
        if spec.lifecycle:
            feeder.activate(spec.name, timeout_s=timeout_s, check=check_alive)
        feeder.wait_inputs_matched(timeout_s=timeout_s, check=check_alive)
        feeder.subscribe_outputs(timeout_s=timeout_s, check=check_alive)
        feeder.clear()
        timeouts = feeder.feed(plan, rate=rate, timeout_s=timeout_s, check=check_alive,
                               settle=lambda: wait_idle(proc.pid))
        feeder.settle(plan.n_expected, settle_s=settle_s, timeout_s=timeout_s)
        log(f"replayed {len(plan.events)} inputs into {spec.name}; {feeder.total()} outputs, {plan.n_expected} recorded")
        return feeder.outputs(), timeouts
