"""Process lifelines: a same-host process's death seen at once, not after a lease.

A DDS liveliness lease can only see a killed publisher after the lease runs out,
and a lease short enough for a 50 ms stop is also short enough to expire when a
living process is starved of CPU for a moment. On one host the kernel knows at
once: when a process ends, however it ends (``kill -9`` included), it closes its
sockets. A :class:`Lifeline` is a listening Unix socket in Linux's abstract
namespace, named after the ROS domain and the node; a :class:`LifelineWatch`
connects to the lifelines it is told about and calls back, from its own thread,
the moment one of them closes. Nothing is ever sent on the connections.

A lifeline is named after its holder's process id (its low 16 bits), because
that is what a subscriber can read from every message at once: Fast DDS (the
rig's middleware) writes it into bytes 4-5 of each participant's GUID prefix,
which rclpy hands over as the publisher GID (:func:`sender_process_key`). The
node's name would need the ROS graph's ``ros_discovery_info``, which was
measured to reach a subscriber up to 3 s after the node's first messages.

Where abstract sockets do not exist (not Linux), the sender's GID is not from
Fast DDS, or the name is taken (two holders whose ids share their low 16 bits),
the lifeline is simply absent and the watcher falls back on whatever else it
has (the driver: the DDS lease). A collision can only make a watcher watch the
wrong process, so stop early: never miss a death the lease would catch.
"""

from __future__ import annotations

import os
import selectors
import socket
import sys
import threading
from typing import Callable, Iterator

__all__ = ["lifeline_name", "sender_process_key", "Lifeline", "LifelineWatch", "SUPPORTED"]

SUPPORTED = sys.platform.startswith("linux")
"""Abstract-namespace Unix sockets (vanish with their process, no file to clean up) are Linux-only."""


_FASTDDS_VENDOR = b"\x01\x0f"  # eProsima's RTPS vendor id, the first two bytes of its GUID prefixes
PROCESS_KEY_MASK = 0xFFFF


def lifeline_name(process_key: int, *, domain_id: int | None = None) -> str:
    """The lifeline of the process whose id's low 16 bits are ``process_key``, on ROS domain
    ``domain_id`` (default: ``ROS_DOMAIN_ID``). A holder passes ``os.getpid()``; the mask is applied here."""
    if domain_id is None:
        try:
            domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0") or "0")
        except ValueError:
            domain_id = 0
    return f"needle-lifeline/{domain_id}/pid-{process_key & PROCESS_KEY_MASK:04x}"


def sender_process_key(gid: bytes) -> int | None:
    """The low 16 bits of the process id of the Fast DDS participant that owns publisher GID
    ``gid`` (rclpy's ``publisher_gid``), or None if ``gid`` is not a Fast DDS one."""
    if len(gid) < 6 or gid[:2] != _FASTDDS_VENDOR:
        return None
    return int.from_bytes(gid[4:6], "little")


def _address(name: str) -> bytes:
    return b"\0" + name.encode()


def _ready(sel: selectors.BaseSelector, closing: Callable[[], bool]) -> Iterator[tuple[socket.socket, object]]:
    """(socket, its registered data) of ``sel`` ready to read, until ``closing()`` or ``sel`` is closed."""
    while not closing():
        try:
            ready = sel.select(timeout=0.5)
        except (OSError, ValueError):
            return
        for key, _ in ready:
            s = key.fileobj
            assert isinstance(s, socket.socket)
            yield s, key.data


def _peer_closed(s: socket.socket) -> bool:
    """True if the other end closed ``s`` (nothing is ever sent on a lifeline: data is ignored)."""
    try:
        return not s.recv(64)
    except BlockingIOError:
        return False
    except OSError:
        return True


class Lifeline:
    """Held by a process whose death others must see at once; closes with it.

    Parameters
    ----------
    name : str
        From :func:`lifeline_name`.

    Attributes
    ----------
    problem : str
        '' if the lifeline is up, else why not (the caller logs it; nothing fails).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.problem = ""
        self._sock: socket.socket | None = None
        self._sel = selectors.DefaultSelector()
        self._closing = False
        self._lock = threading.Lock()
        if not SUPPORTED:
            self.problem = f"lifeline {name}: abstract Unix sockets need Linux (platform {sys.platform})"
            return
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.bind(_address(name))
            sock.listen(16)
        except OSError as exc:
            sock.close()
            self.problem = f"lifeline {name}: {exc.strerror or exc} (another process of that name?)"
            return
        sock.setblocking(False)
        self._sock = sock
        self._sel.register(sock, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._serve, name="lifeline", daemon=True)
        self._thread.start()

    @property
    def up(self) -> bool:
        return self._sock is not None

    def _serve(self) -> None:
        # Accept watchers and keep their connections open; close the ones a watcher closed.
        # The lock orders this with close(): a watcher accepted while the lifeline closes is
        # closed too (once, registered after close() had closed the rest, it was never closed,
        # and that watcher never saw the end).
        for s, _ in _ready(self._sel, lambda: self._closing):
            if s is self._sock:
                try:
                    conn, _addr = s.accept()
                except OSError:
                    continue
                with self._lock:
                    if self._closing:
                        conn.close()
                        return
                    conn.setblocking(False)
                    self._sel.register(conn, selectors.EVENT_READ)
            elif _peer_closed(s):
                with self._lock:
                    if self._closing:
                        return
                    self._sel.unregister(s)
                    s.close()

    def close(self) -> None:
        """Close the lifeline (a normal shutdown): every watcher sees it end."""
        with self._lock:
            self._closing = True
            for key in list(self._sel.get_map().values()):
                s = key.fileobj
                if isinstance(s, socket.socket):
                    s.close()
            self._sock = None
            self._sel.close()


class LifelineWatch:
    """Connects to lifelines and calls ``on_closed(name)`` from its thread when one closes.

    Parameters
    ----------
    on_closed : callable
        Called once per watched lifeline that closes, on the watch thread.
    """

    def __init__(self, on_closed: Callable[[str], None]) -> None:
        self._on_closed = on_closed
        self._sel = selectors.DefaultSelector()
        self._lock = threading.Lock()
        self._names: dict[str, socket.socket] = {}
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ)
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="lifeline-watch", daemon=True)
        self._thread.start()

    def watching(self, name: str) -> bool:
        with self._lock:
            return name in self._names

    def watch(self, name: str) -> str:
        """Watch lifeline ``name``; '' once watched (or already), else why it cannot be."""
        if not SUPPORTED:
            return f"lifeline {name}: abstract Unix sockets need Linux"
        with self._lock:
            if name in self._names:
                return ""
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.connect(_address(name))
            except OSError as exc:
                sock.close()
                return f"lifeline {name}: {exc.strerror or exc}"
            sock.setblocking(False)
            self._names[name] = sock
            self._sel.register(sock, selectors.EVENT_READ, name)
        self._wake_w.send(b"w")
        return ""

    def _run(self) -> None:
        for s, data in _ready(self._sel, lambda: self._closing):
            if s is self._wake_r:
                try:
                    s.recv(256)
                except OSError:
                    pass
                continue
            if not _peer_closed(s):
                continue
            name = str(data)
            with self._lock:
                self._sel.unregister(s)
                s.close()
                self._names.pop(name, None)
            self._on_closed(name)

    def close(self) -> None:
        self._closing = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        self._thread.join(timeout=2.0)
        with self._lock:
            for s in self._names.values():
                s.close()
            self._names.clear()
        self._wake_r.close()
        self._wake_w.close()
        self._sel.close()
