"""Helpers for process-level tests over DDS.

Every test graph gets its own ``ROS_DOMAIN_ID`` (held by an flock on a file in
the temp dir, so parallel pytest processes on one machine never share one) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Nodes are started as separate OS
processes from their installed executables (``.venv/lib/<pkg>/<exe>``, the file
``ros2 run`` starts) and are killed, with their process group, at the end.
Waiting is always on a condition with a deadline, never on a bare sleep.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"
PYTHON = VENV / "bin" / "python"

__all__ = [
    "ROOT",
    "VENV",
    "PYTHON",
    "allocate_domain_id",
    "ros_env",
    "wait_for",
    "NodeProcess",
    "RosGraph",
]

_LOCK_DIR = Path(tempfile.gettempdir()) / "needle-ros-domains"
_held: list[Any] = []


def allocate_domain_id(first: int = 20, last: int = 200) -> int:
    """Reserve a free ROS domain id for the life of this process.

    With LOCALHOST discovery the domain id selects the ports, so two graphs on
    one machine with different ids never see each other.
    """
    _LOCK_DIR.mkdir(exist_ok=True)
    start = first + (os.getpid() * 7919) % (last - first)
    for k in range(last - first):
        did = first + (start - first + k) % (last - first)
        fh = open(_LOCK_DIR / f"{did}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _held.append(fh)
        return did
    raise RuntimeError("no free ROS domain id")


def ros_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a node process on ``domain_id``."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        AMENT_PREFIX_PATH=str(VENV),
        PYTHONUNBUFFERED="1",
        RCUTILS_LOGGING_BUFFERED_STREAM="0",
        RCUTILS_COLORIZED_OUTPUT="0",
    )
    if extra:
        env.update(extra)
    return env


def wait_for(
    predicate: Callable[[], Any],
    *,
    timeout_s: float,
    what: str,
    interval_s: float = 0.01,
) -> Any:
    """Poll ``predicate`` until it returns a truthy value; fail after ``timeout_s``.

    Returns the truthy value. Raises ``TimeoutError`` naming ``what``.
    """
    deadline = time.monotonic() + timeout_s
    gate = threading.Event()
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
        gate.wait(interval_s)


@dataclass
class NodeProcess:
    """One node started as its own OS process, with its output in a log file."""

    name: str
    argv: list[str]
    env: dict[str, str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None

    def start(self) -> "NodeProcess":
        log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            self.argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        log.close()
        return self

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def signal(self, sig: int) -> None:
        if self.alive():
            os.killpg(self.pid, sig)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT, then SIGKILL of the whole process group after ``timeout_s``."""
        if self.proc is None:
            return None
        if self.alive():
            try:
                os.killpg(self.pid, signal.SIGINT)
                self.proc.wait(timeout=timeout_s)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                pass
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return self.proc.wait(timeout=timeout_s)


def _param_args(params: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for k, v in params.items():
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            text = "[" + ",".join(str(x) for x in v) + "]"
        else:
            text = str(v)
        out += ["-p", f"{k}:={text}"]
    return out


@dataclass
class RosGraph:
    """A private ROS graph for one test: its domain, its processes, an in-test node.

    Use as a context manager. ``node`` is an rclpy node in the test process,
    spun by a background executor thread, on the same domain.
    """

    tmp_dir: Path
    domain_id: int = field(default_factory=allocate_domain_id)
    procs: list[NodeProcess] = field(default_factory=list)
    node: Any = None
    _context: Any = None
    _executor: Any = None
    _thread: threading.Thread | None = None

    @property
    def env(self) -> dict[str, str]:
        return ros_env(self.domain_id)

    def __enter__(self) -> "RosGraph":
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self._context = rclpy.Context()
        rclpy.init(context=self._context, domain_id=self.domain_id)
        self.node = rclpy.create_node(f"test_{os.getpid()}", context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        return self

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass

    def __exit__(self, *exc: object) -> None:
        for p in reversed(self.procs):
            p.stop()
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=2.0)
        if self.node is not None:
            self.node.destroy_node()
        if self._context is not None and self._context.ok():
            self._context.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        # The shared memory of the nodes this graph killed (the fault tests' SIGKILLs) goes with
        # it, once 2 s old: the next graph's participants would open the same ports.
        from needle_cli.shm_clean import clean_stale

        clean_stale()

    def spawn(
        self,
        package: str,
        executable: str,
        *,
        params: Mapping[str, Any] | None = None,
        args: Sequence[str] = (),
        name: str | None = None,
        env: Mapping[str, str] | None = None,
    ) -> NodeProcess:
        """Start ``.venv/lib/<package>/<executable>`` (what ``ros2 run`` starts)."""
        exe = VENV / "lib" / package / executable
        argv = [str(exe), *args]
        if params:
            argv += ["--ros-args", *_param_args(params)]
        label = name or executable
        proc = NodeProcess(
            name=label,
            argv=argv,
            env=ros_env(self.domain_id, env),
            log_path=self.tmp_dir / f"{label}.{len(self.procs)}.log",
        )
        self.procs.append(proc.start())
        return proc

    def spawn_python(self, script: Path, *args: str, name: str) -> NodeProcess:
        """Start a Python script with the venv's interpreter (for test peers)."""
        proc = NodeProcess(
            name=name,
            argv=[str(PYTHON), str(script), *args],
            env=self.env,
            log_path=self.tmp_dir / f"{name}.{len(self.procs)}.log",
        )
        self.procs.append(proc.start())
        return proc

    def wait_for_service(self, srv_type: Any, name: str, *, timeout_s: float = 20.0) -> Any:
        client = self.node.create_client(srv_type, name)
        wait_for(lambda: client.service_is_ready(), timeout_s=timeout_s, what=f"service {name}")
        return client

    def call(self, client: Any, request: Any, *, timeout_s: float = 10.0) -> Any:
        future = client.call_async(request)
        wait_for(future.done, timeout_s=timeout_s, what=f"response from {client.srv_name}")
        return future.result()

    def collect(self, msg_type: Any, topic: str, *, qos: Any = 10, raw: bool = False) -> list[Any]:
        """Subscribe and return the list that received messages are appended to."""
        got: list[Any] = []
        self.node.create_subscription(msg_type, topic, got.append, qos, raw=raw)
        return got

    def iter_procs(self) -> Iterator[NodeProcess]:
        return iter(self.procs)
