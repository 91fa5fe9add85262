"""The rig's announcement (iso_interfaces/RigInfo on `rig_info`): what a rig process on
topics (iso_plant_sim, iso_daq_bridge) samples, and the controller's check that it agrees.

In one process (iso_rig, iso_sim_rig) the loop checks the rate itself (core/loop.py). Over
topics the controller cannot see the rig's settings, so the rig announces them, latched, and
a controller that disagrees commands zero force and says why instead of running a law
designed for another rate or another rig.
"""

from __future__ import annotations

from iso_interfaces.msg import RigInfo
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from . import topics

__all__ = ['LATCHED_QOS', 'RIG_INFO_QOS', 'announce_rig', 'rig_disagreement']

#: Latched: a node that starts later still gets the last message (the rig's announcement,
#: the controller's design).
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: A controller that starts after the rig still gets the announcement.
RIG_INFO_QOS = LATCHED_QOS


def announce_rig(node, rig_name: str, sample_rate_hz: float):
    """Publish what this rig process samples, once and latched; returns the publisher (keep
    it: the announcement lives as long as the publisher)."""
    publisher = node.create_publisher(RigInfo, topics.RIG_INFO_TOPIC, RIG_INFO_QOS)
    info = RigInfo(source=node.get_name(), rig_name=rig_name,
                   sample_rate_hz=float(sample_rate_hz))
    info.header.stamp = node.get_clock().now().to_msg()
    info.header.frame_id = topics.RIG_FRAME
    publisher.publish(info)
    return publisher


def rig_disagreement(info, rig_name: str, sample_rate_hz: float) -> str | None:
    """Why a controller for `rig_name` at `sample_rate_hz` must not command the rig that
    announced `info` (a RigInfo), or None when they agree. An empty rig_name on either side
    is not checked (a bridge that was not told its rig's name)."""
    rate = float(info.sample_rate_hz)
    if abs(rate - sample_rate_hz) > 1e-9 * max(rate, sample_rate_hz):
        return (f'{info.source or "the rig"} samples at {rate:g} Hz but the controller runs at '
                f'{sample_rate_hz:g} Hz: set both sample_rate_hz to the same rate')
    if info.rig_name and rig_name and info.rig_name != rig_name:
        return (f'{info.source or "the rig"} runs rig {info.rig_name!r} but the controller '
                f'was designed for rig {rig_name!r}: give the controller that rig\'s file '
                '(rig_file)')
    return None
