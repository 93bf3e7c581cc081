"""Answers the driver's link probes where no hardware_sim runs (a replay, a test).

The driver starts no motion from rest until the consumer of its step pulses has
answered a link probe (``needle_driver.link``). hardware_sim answers them; a
replay of the driver alone, or a tool that reads the chunks in its place, must
answer them the same way: on ``/needle/step_link``, the probe's stamp, and its
number (``sequence``) as ``frame_id``.
"""

from __future__ import annotations

from typing import Any

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from needle_core.chunking import is_link_probe_msg
from needle_interfaces.msg import StepPulseTrain

__all__ = ["LinkPeer", "LINK_TOPIC", "PULSES_TOPIC"]

LINK_TOPIC = "/needle/step_link"
PULSES_TOPIC = "/needle/step_pulses"


class LinkPeer:
    """Subscribes to the chunks on ``node`` and answers every link probe among them."""

    def __init__(self, node: Any) -> None:
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self._pub = node.create_publisher(Header, LINK_TOPIC, qos)
        self._sub = node.create_subscription(StepPulseTrain, PULSES_TOPIC, self._on_chunk, qos)
        self.answered = 0

    def _on_chunk(self, msg: StepPulseTrain) -> None:
        if is_link_probe_msg(msg):
            self._pub.publish(Header(stamp=msg.header.stamp, frame_id=str(int(msg.sequence))))
            self.answered += 1
