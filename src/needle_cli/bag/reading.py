"""Reading a bag back, without a ROS graph, with two independent readers.

:func:`read_raw` and :func:`read_decoded` use rosbags (with the rig's
typestore); :func:`read_mcap` uses the ``mcap`` package and decodes with
``mcap-ros2-support``, from the schemas stored in the file itself, so a bag
that both read identically is readable by tools that know nothing of this
project.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, NamedTuple, Sequence

from rosbags.rosbag2 import Reader

from .types import typestore

__all__ = ["RawMessage", "TopicInfo", "BagInfo", "read_raw", "read_decoded", "read_mcap", "bag_info", "mcap_files", "custom_data", "metadata"]


class RawMessage(NamedTuple):
    """One stored message: topic, type, log time (ns) and its CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


class TopicInfo(NamedTuple):
    topic: str
    msgtype: str
    count_rosbags: int
    count_mcap: int


@dataclass(frozen=True)
class BagInfo:
    """A bag's contents as read by both readers.

    ``decoded_equal``: both see the same messages (topic, log time, bytes) and
    every message mcap-ros2-support can decode decodes to the same values as
    with rosbags; ``mcap_undecodable`` names the schemas it cannot decode.
    """

    path: Path
    storage: str
    version: int
    topics: tuple[TopicInfo, ...]
    start_ns: int
    duration_ns: int
    custom_data: dict[str, str]
    decoded_equal: bool
    mcap_undecodable: tuple[str, ...] = ()

    @property
    def consistent(self) -> bool:
        """Both readers see the same counts and the same decoded contents."""
        return self.decoded_equal and all(t.count_rosbags == t.count_mcap for t in self.topics)

    def as_dict(self) -> dict[str, Any]:
        recorder = self.custom_data.get("needle.recorder")
        return {
            "path": str(self.path),
            "storage": self.storage,
            "version": self.version,
            "start_s": self.start_ns * 1e-9,
            "duration_s": self.duration_ns * 1e-9,
            "topics": [t._asdict() for t in self.topics],
            "message_count": sum(t.count_rosbags for t in self.topics),
            "readers_agree": self.consistent,
            "mcap_ros2_undecodable_types": list(self.mcap_undecodable),
            "recorder": json.loads(recorder) if recorder else None,
        }


def read_raw(path: Path | str, *, topics: Sequence[str] | None = None) -> Iterator[RawMessage]:
    """Every message in log-time order, as stored (rosbags)."""
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t_ns, data in reader.messages(connections=conns):
            yield RawMessage(conn.topic, conn.msgtype, int(t_ns), bytes(data))


def read_decoded(path: Path | str, *, topics: Sequence[str] | None = None) -> Iterator[tuple[RawMessage, Any]]:
    """Every message with its rosbags-decoded object."""
    store = typestore()
    for raw in read_raw(path, topics=topics):
        yield raw, store.deserialize_cdr(raw.data, raw.msgtype)


def metadata(path: Path | str) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of the bag's metadata.yaml."""
    import yaml

    text = (Path(path) / "metadata.yaml").read_text()
    return dict(yaml.safe_load(text)["rosbag2_bagfile_information"])


def custom_data(path: Path | str) -> dict[str, str]:
    """The ``custom_data`` of the bag's metadata.yaml (empty when absent)."""
    return dict(metadata(path).get("custom_data") or {})


def mcap_files(path: Path | str) -> list[Path]:
    return [Path(path) / p for p in metadata(path)["relative_file_paths"]]


def read_mcap(path: Path | str, *, undecodable: set[str] | None = None) -> Iterator[tuple[str, int, bytes, Any]]:
    """(topic, log time ns, CDR bytes, decoded) from the MCAP file(s), with the
    independent ``mcap`` reader and the ``mcap-ros2-support`` decoder.

    mcap-ros2-support cannot parse some schemas ROS itself writes (its vendored
    rosidl parser rejects type names with an underscore, such as an action's
    ``Insert_FeedbackMessage``); such messages are yielded with ``decoded`` None
    and their schema names are added to ``undecodable``.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    for file in mcap_files(path):
        with open(file, "rb") as fh:
            reader = make_reader(fh)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                if schema is None:
                    decoded = None
                else:
                    if schema.id not in decoders:
                        try:
                            decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
                        except Exception:  # the decoder's parser errors have no common base class
                            decoders[schema.id] = None
                    decoder = decoders[schema.id]
                    decoded = decoder(message.data) if decoder is not None else None
                    if decoder is None and undecodable is not None:
                        undecodable.add(schema.name)
                yield channel.topic, int(message.log_time), bytes(message.data), decoded


def _same(a: Any, b: Any) -> bool:
    """A rosbags object and an mcap_ros2 object hold the same values."""
    from .compare import flatten

    fa = flatten(a)
    fb = _flatten_mcap(b)
    if fa.keys() != fb.keys():
        return False
    for k, va in fa.items():
        vb = fb[k]
        if isinstance(va, float) and isinstance(vb, float) and va != va and vb != vb:
            continue
        if va != vb:
            return False
    return True


def _flatten_mcap(obj: Any, path: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    # mcap_ros2 decodes to dynamic classes with __slots__; sequences are lists
    # (bytes for uint8[]), times are objects with sec/nanosec.
    out = {} if out is None else out
    slots = getattr(obj, "__slots__", None)
    if slots is not None and set(slots) == {"sec", "nanosec"}:
        out[path] = (int(obj.sec), int(obj.nanosec))
    elif slots is not None:
        # Constants appear as slots too; ROS names them in upper case, fields in lower.
        for name in (n for n in slots if not n.isupper()):
            _flatten_mcap(getattr(obj, name), f"{path}.{name}" if path else name, out)
    elif isinstance(obj, (list, tuple, bytes)):
        out[f"{path}[len]"] = len(obj)
        scalar = all(not hasattr(v, "__slots__") for v in obj)
        for i, v in enumerate(obj):
            if scalar:
                out[f"{path}[{i}]"] = v
            else:
                _flatten_mcap(v, f"{path}[{i}]", out)
    else:
        out[path] = obj
    return out


def bag_info(path: Path | str) -> BagInfo:
    """Read the whole bag with both readers and compare what they see."""
    path = Path(path)
    meta = metadata(path)
    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        start, duration = int(reader.start_time), int(reader.duration)
    storage = str(meta.get("storage_identifier", ""))
    version = int(meta.get("version", 0))
    custom = dict(meta.get("custom_data") or {})
    store = typestore()
    rb = list(read_raw(path))
    undecodable: set[str] = set()
    mc = list(read_mcap(path, undecodable=undecodable))
    n_rb = Counter(m.topic for m in rb)
    n_mc = Counter(m[0] for m in mc)
    equal = len(rb) == len(mc)
    if equal:
        # Same order (log time, ties in file order), same bytes, same decoded values.
        for a, b in zip(sorted(rb, key=lambda m: (m.timestamp_ns, m.topic, m.data)), sorted(mc, key=lambda m: (m[1], m[0], m[2]))):
            if a.topic != b[0] or a.timestamp_ns != b[1] or a.data != b[2]:
                equal = False
                break
            if b[3] is not None and not _same(store.deserialize_cdr(a.data, a.msgtype), b[3]):
                equal = False
                break
    topics = tuple(TopicInfo(t, types[t], n_rb.get(t, 0), n_mc.get(t, 0)) for t in sorted(types))
    return BagInfo(path, storage, version, topics, start if rb else 0, duration if rb else 0, custom, equal,
                   tuple(sorted(undecodable)))
