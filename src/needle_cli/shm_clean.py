"""Remove the Fast DDS shared-memory files that no live process holds.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, rmw_fastrtps always adds Fast DDS's
shared-memory transport (it replaces the transports of any XML profile with its own). Each
participant then keeps, in ``/dev/shm``, a data segment (``fastdds_<16 hex>`` with an
``_el`` lock file) and listening ports (``fastdds_port<N>``, an ``_el`` or ``_sl`` lock
file and a ``sem.fastdds_port<N>_mutex`` semaphore). A process that ends without closing
its participant (SIGKILL, a crash, a stop under a deadline) leaves them behind. A port left
behind still lists its dead listeners, and the next participant that opens the same port
(the same domain and participant index) waits in Fast DDS's health check of the port for
those listeners, up to a second, before it rebuilds it. Fast DDS's own ``fastdds shm clean``
removes a port only while its lock file is there; most left-behind ports here had lost it.

:func:`clean_stale` removes every such file group (a port's or a segment's files together)
of which no file is mapped or open by any process, and none is younger than ``min_age_s``
(a participant starting now creates a file, then maps or locks it). It only removes files
owned by the calling user, and it never touches a group that any process it can see holds.
"""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CleanReport", "clean_stale", "held_paths", "group_key"]

SHM_DIR = Path("/dev/shm")
_FASTDDS = re.compile(r"^(?:sem\.)?(fastdds_(?:port\d+|[0-9a-f]{16}))(?:_el|_sl|_mutex)?$")


@dataclass(frozen=True)
class CleanReport:
    """What :func:`clean_stale` did: the files removed and the groups left because a process holds them."""

    removed: tuple[str, ...]
    groups_removed: int
    groups_in_use: int

    def summary(self) -> str:
        return (f"removed {len(self.removed)} stale Fast DDS shared-memory files ({self.groups_removed} ports "
                f"and segments no live process held); {self.groups_in_use} in use")


def group_key(name: str) -> str | None:
    """The port or segment a file in the shared-memory directory belongs to (None: not Fast DDS's)."""
    m = _FASTDDS.match(name)
    return m.group(1) if m else None


def held_paths(shm_dir: Path = SHM_DIR, proc_root: Path = Path("/proc")) -> set[str]:
    """The file names in ``shm_dir`` that some process maps or has open (the processes it may read)."""
    prefix = str(shm_dir) + "/"
    held: set[str] = set()
    for pid_dir in proc_root.iterdir():
        if not pid_dir.name.isdigit():
            continue
        try:
            with open(pid_dir / "maps", encoding="utf-8", errors="replace") as maps:
                for line in maps:
                    at = line.find(prefix)
                    if at >= 0:
                        held.add(line[at + len(prefix):].rstrip("\n").removesuffix(" (deleted)"))
            for fd in (pid_dir / "fd").iterdir():
                try:
                    target = os.readlink(fd)
                except FileNotFoundError:
                    continue  # closed meanwhile: the process's other descriptors still count
                if target.startswith(prefix):
                    held.add(target[len(prefix):])
        except (FileNotFoundError, ProcessLookupError, PermissionError, NotADirectoryError):
            continue  # gone meanwhile, or another user's (whose files are not removed here)
    return held


def clean_stale(shm_dir: Path = SHM_DIR, *, min_age_s: float = 2.0, proc_root: Path = Path("/proc"),
                now_s: float | None = None) -> CleanReport:
    """Remove the Fast DDS file groups in ``shm_dir`` that no process holds (see the module)."""
    if not shm_dir.is_dir():
        return CleanReport((), 0, 0)
    groups: dict[str, list[os.DirEntry[str]]] = {}
    with os.scandir(shm_dir) as entries:
        for entry in entries:
            key = group_key(entry.name)
            if key is not None:
                groups.setdefault(key, []).append(entry)
    held = held_paths(shm_dir, proc_root)
    uid = os.getuid()
    now = time.time() if now_s is None else now_s
    removed: list[str] = []
    stale = in_use = 0
    for files in groups.values():
        try:
            stats = [f.stat(follow_symlinks=False) for f in files]
        except FileNotFoundError:
            continue  # its owner removed it meanwhile
        if any(f.name in held for f in files):
            in_use += 1
            continue
        if any(s.st_uid != uid or now - max(s.st_mtime, s.st_ctime) < min_age_s for s in stats):
            continue
        stale += 1
        for f in files:
            try:
                os.unlink(f.path)
                removed.append(f.name)
            except FileNotFoundError:
                pass
    return CleanReport(tuple(sorted(removed)), stale, in_use)
