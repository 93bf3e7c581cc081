"""QoS at the edge between rclpy and a bag (imports rclpy: used by the recorder
and the replayer only).

A recorder must subscribe with a QoS every publisher on the topic is compatible
with, as ``ros2 bag record`` does: reliable and transient-local only if every
publisher offers it, otherwise best effort / volatile (which match anything).
"""

from __future__ import annotations

from typing import Any, Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

__all__ = ["adapted_qos", "to_bag_qos", "publisher_qos", "replay_publisher_qos"]


def adapted_qos(offered: Sequence[QoSProfile], *, depth: int = 1000) -> QoSProfile:
    """A subscription QoS compatible with every one of ``offered``.

    A reliable subscription keeps all samples (a slow reader then throttles the
    writer instead of overwriting unread samples); a best-effort one keeps the
    last ``depth``.
    """
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _qos_time(duration: Any) -> QosTime:
    ns = int(duration.nanoseconds)
    sec, nsec = divmod(ns, 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def to_bag_qos(p: QoSProfile) -> Qos:
    """rclpy's QoSProfile as the rosbags Qos that goes into the bag's metadata."""
    return Qos(
        history=QosHistory(int(p.history)),
        depth=int(p.depth),
        reliability=QosReliability(int(p.reliability)),
        durability=QosDurability(int(p.durability)),
        deadline=_qos_time(p.deadline),
        lifespan=_qos_time(p.lifespan),
        liveliness=QosLiveliness(int(p.liveliness)),
        liveliness_lease_duration=_qos_time(p.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(p.avoid_ros_namespace_conventions),
    )


def replay_publisher_qos(*, depth: int = 1000) -> QoSProfile:
    """A publisher QoS every subscriber matches: reliable and transient-local
    (a volatile publisher would not match a transient-local subscription), with
    a deep queue so that a burst is not overwritten before it is delivered."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def publisher_qos(node: Any, topic: str) -> list[QoSProfile]:
    """The QoS offered by every publisher of ``topic`` the graph knows now."""
    return [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
