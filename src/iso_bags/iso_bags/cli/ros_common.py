"""rclpy helpers of the bag tools' nodes: message classes, QoS, signals."""

from __future__ import annotations

import importlib
import signal

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_controller import topics as contract

__all__ = ['message_class', 'sample_qos', 'StopFlag']


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'; None if the package is not importable."""
    try:
        package, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        return None


def sample_qos(reliable: bool = True, keep_for_late_joiners: bool = False) -> QoSProfile:
    """Keep-last, depth topics.SAMPLE_QUEUE_DEPTH; reliable unless told; volatile, or
    transient-local when keep_for_late_joiners: a subscriber that asks for transient-local
    and matches late then still gets the last depth messages (a volatile one is unaffected)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=contract.SAMPLE_QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if keep_for_late_joiners
                      else DurabilityPolicy.VOLATILE)


class StopFlag:
    """Set by SIGINT or SIGTERM (rclpy's own handlers are off), so loops end cleanly."""

    def __init__(self):
        self.signal = None
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, signum, frame):
        self.signal = signum

    def __bool__(self):
        return self.signal is not None
