"""The lockstep simulators' side of recording backpressure (core/backpressure.py): a
RecorderGate fed by the recorders' recorder/progress, the wait for them at the start, and
the wait for the last sample before exit (a publisher's unacknowledged messages die with
its process). Used by iso_sim_rig (batch topics) and iso_plant_sim (per-sample topics).
"""

from __future__ import annotations

import time

from iso_controller import topics
from iso_controller.core.backpressure import RecorderGate

__all__ = ['recorder_gate', 'wait_for_progress', 'wait_until_recorded']


def recorder_gate(node, watched_topic: str, max_lead: int | None = None):
    """A gate for a lockstep simulator `node` (its wait_for_subscribers and
    recorder_lead_samples parameters), or None when it records nothing or is not lockstep.
    `watched_topic`: the fully qualified topic the recorders subscribe to; a recorder whose
    subscription has left it is no longer waited for. `max_lead`: what the transport holds
    in flight (a per-sample topic's queue depth): the lead is capped there."""
    wanted = node.get_parameter('wait_for_subscribers').value
    lead = node.get_parameter('recorder_lead_samples').value
    if max_lead is not None:
        lead = min(lead, max_lead)
    if node.clock_mode != 'lockstep' or not wanted or not lead:
        return None
    from iso_interfaces.msg import RecorderProgress
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    # The subscribers waited for may include a controller (it reports no progress): wait
    # for at least one recorder, and for every recorder that reports.
    gate = RecorderGate(1, lead)
    node.create_subscription(
        RecorderProgress, topics.RECORDER_PROGRESS_TOPIC,
        lambda m: gate.update(m.recorder, m.topics, m.last_sample_index),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def forget_the_gone():        # a recorder that stopped must not hold the loop forever
        present = [f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                   for i in node.get_subscriptions_info_by_topic(watched_topic)]
        for name in gate.forget_unsubscribed(present):
            node.get_logger().info(f'recorder {name} has gone: no longer waited for')

    node.create_timer(0.5, forget_the_gone)
    return gate


def wait_for_progress(gate, executor, node, topic: str | None = None,
                      timeout_s: float = 1.5, match_timeout_s: float = 20.0) -> None:
    """After the subscribers matched: wait until a recorder reports its progress (at most
    timeout_s: subscribers that report none, a controller or a recorder that is not
    iso_record, get no backpressure, and the log says so), then until it lists `topic`:
    its own side has matched this publisher, so sample 0 reaches it (a loaded machine's
    recorder matched more than a second after our side did)."""
    if gate is None or not gate.active:
        return
    give_up = time.monotonic() + timeout_s
    while gate.reporting < gate.recorders and time.monotonic() < give_up:
        executor.spin_once(timeout_sec=0.05)
    if topic is not None and gate.reporting >= gate.recorders:
        give_up = time.monotonic() + match_timeout_s
        while gate.listing(topic) < gate.reporting and time.monotonic() < give_up:
            executor.spin_once(timeout_sec=0.05)
    if gate.reporting < gate.recorders:
        gate.active = False
        node.get_logger().info(
            f'no recorder reports its progress on {topics.RECORDER_PROGRESS_TOPIC}: no '
            'backpressure (a recorder that is not iso_record may lose samples when slow)')
    else:
        node.get_logger().info(f'{gate.reporting} recorder(s) report progress: the '
                               f'simulation waits for them (recorder_lead_samples '
                               f'{gate.lead_samples})')


def wait_until_recorded(gate, last_index: int, executor, node, timeout_s=60.0) -> None:
    """Before exiting: wait until the recorders have written sample `last_index`."""
    if gate is None or not gate.active:
        return
    give_up = time.monotonic() + timeout_s
    while (gate.slowest() is None or gate.slowest() < last_index) \
            and time.monotonic() < give_up:
        executor.spin_once(timeout_sec=0.05)
    if gate.slowest() is None or gate.slowest() < last_index:
        node.get_logger().warning(f'the recorders had not written the last sample after '
                                  f'{timeout_s:g} s')
