"""The recorder's core: raw CDR messages into a rosbag2 bag (MCAP storage), with counts.

ROS-free: it is handed ``(topic, CDR bytes, receive time)`` by whoever
subscribes (:mod:`needle_cli.bag.recorder_node` over DDS, a test directly) and
writes the bytes as received, nothing decoded or re-encoded, with rosbags'
rosbag2 writer. It counts every message handed to it and every message the
writer accepted, per topic, so that a recording says what it lost.

:meth:`Recorder.close` finalises the MCAP file (summary, index) and writes
``metadata.yaml``; it is idempotent, and safe to call from a signal-driven
shutdown path. The counts also go into the metadata's ``custom_data`` under
``needle.recorder`` (JSON), so ``needle bag info`` can show them later.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any, Literal, Mapping, NamedTuple, Sequence

from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from .types import definition, typestore

__all__ = ["BAG_VERSION", "TopicStats", "RecordStats", "Recorder"]

# rosbag2 metadata version written by Kilted's rosbag2 (9 adds per-topic type hashes).
BAG_VERSION: Literal[9] = 9


class TopicStats(NamedTuple):
    """Counts for one topic: handed to the recorder vs accepted by the writer."""

    topic: str
    msgtype: str
    received: int
    written: int
    note: str = ""


class RecordStats(NamedTuple):
    """What a recording holds."""

    path: Path
    topics: tuple[TopicStats, ...]

    @property
    def received(self) -> int:
        return sum(t.received for t in self.topics)

    @property
    def written(self) -> int:
        return sum(t.written for t in self.topics)

    @property
    def complete(self) -> bool:
        """Every received message was written."""
        return all(t.received == t.written for t in self.topics)

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "received": self.received,
            "written": self.written,
            "complete": self.complete,
            "topics": [t._asdict() for t in self.topics],
        }


class Recorder:
    """Write raw messages into a new bag directory.

    Parameters
    ----------
    path : Path
        The bag directory to create (must not exist).
    custom_data : mapping of str to str, optional
        Written into ``metadata.yaml`` (``custom_data``).

    Notes
    -----
    Thread-safe: one lock serialises the writer, so callbacks of a
    multi-threaded executor may call :meth:`write` concurrently.
    """

    def __init__(self, path: Path | str, *, custom_data: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        self._store = typestore()
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._lock = threading.Lock()
        self._conns: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._received: dict[str, int] = {}
        self._written: dict[str, int] = {}
        self._notes: dict[str, str] = {}
        self._custom = dict(custom_data or {})
        self._open = False
        self._stats: RecordStats | None = None

    # ------------------------------------------------------------------ life cycle
    def open(self) -> "Recorder":
        self._writer.open()
        self._open = True
        return self

    def __enter__(self) -> "Recorder":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._open

    # -------------------------------------------------------------------- topics
    def add_topic(self, topic: str, msgtype: str, *, qos: Sequence[Qos] = ()) -> bool:
        """Declare ``topic`` before writing to it.

        Returns False (and notes why) when the type is unknown to the typestore:
        the bag could not carry its definition, so its messages are counted as
        received and not written.
        """
        with self._lock:
            if topic in self._types:
                return topic in self._conns
            self._types[topic] = msgtype
            self._received[topic] = 0
            self._written[topic] = 0
            if msgtype not in self._store.fielddefs:
                self._notes[topic] = f"type {msgtype} unknown to the typestore: not written"
                return False
            msgdef, rihs01 = definition(msgtype)
            self._conns[topic] = self._writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(qos)
            )
            return True

    def has_topic(self, topic: str) -> bool:
        with self._lock:
            return topic in self._types

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> bool:
        """Store one message's CDR bytes as received. Returns whether it was written."""
        with self._lock:
            self._received[topic] = self._received.get(topic, 0) + 1
            conn = self._conns.get(topic)
            if conn is None or not self._open:
                if topic not in self._notes:
                    self._notes[topic] = "not declared" if conn is None else "arrived after close"
                return False
            self._writer.write(conn, int(timestamp_ns), bytes(data))
            self._written[topic] += 1
            return True

    def set_custom_data(self, key: str, value: str) -> None:
        with self._lock:
            self._custom[key] = value

    # --------------------------------------------------------------------- result
    def stats(self) -> RecordStats:
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> RecordStats:
        return RecordStats(
            path=self.path,
            topics=tuple(
                TopicStats(t, self._types.get(t, "?"), self._received[t], self._written.get(t, 0), self._notes.get(t, ""))
                for t in sorted(self._received)
            ),
        )

    def close(self) -> RecordStats:
        """Finalise the MCAP file and write metadata.yaml (idempotent)."""
        with self._lock:
            if self._stats is not None:
                return self._stats
            if self._open:
                stats = self._snapshot()
                for key, value in self._custom.items():
                    self._writer.set_custom_data(key, value)
                self._writer.set_custom_data("needle.recorder", json.dumps(stats.as_dict()))
                self._writer.close()
                self._open = False
            self._stats = self._snapshot()
            return self._stats
