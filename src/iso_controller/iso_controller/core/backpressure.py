"""Lockstep backpressure from recorders: a simulated rig in lockstep owns its clock, so it
can wait for a slow recorder instead of outrunning it. RecorderGate holds the source back
while it is more than `lead_samples` ahead of the slowest recorder's newest written sample
(iso_record publishes that on recorder/progress). Free-running sources cannot wait: their
losses are counted instead (docs/bags.md).
"""

from __future__ import annotations

__all__ = ['RecorderGate']


class RecorderGate:
    """Whether a lockstep source may hand sample n on, given what its recorders wrote.

    Args:
        recorders: how many recorders to wait for (0: no gate).
        lead_samples: the most samples the source may run ahead of the slowest recorder
            (bounded by what the transport can hold in flight; 0: no gate).
    """

    def __init__(self, recorders: int, lead_samples: int):
        if recorders < 0 or lead_samples < 0:
            raise ValueError(f'recorders and lead_samples must be >= 0, got {recorders}, '
                             f'{lead_samples}')
        self.recorders = int(recorders)
        self.lead_samples = int(lead_samples)
        self.active = self.recorders > 0 and self.lead_samples > 0
        self._written: dict[str, int] = {}      # recorder -> newest sample index written
        self._topics: dict[str, set] = {}       # recorder -> the topics it has matched
        self.refusals = 0                       # times the source was held back
        self._seen: set[str] = set()            # recorders seen subscribed at some point

    def update(self, recorder: str, topics, last_sample_index) -> None:
        """A recorder's progress: the newest sample index written per topic (-1: none). The
        batch topics decide when there are any (the per-sample topics of an in-process loop
        carry every N-th sample only); a recorder that records nothing yet counts as -1."""
        self._topics[recorder] = set(topics)
        pairs = list(zip(topics, last_sample_index))
        batches = [index for topic, index in pairs if topic.endswith('_batch')]
        chosen = batches or [index for _topic, index in pairs]
        self._written[recorder] = min(chosen) if chosen else -1

    @property
    def reporting(self) -> int:
        """Recorders heard from so far."""
        return len(self._written)

    def listing(self, topic: str) -> int:
        """Recorders that have matched `topic` (list it in their progress)."""
        return sum(topic in topics for topics in self._topics.values())

    def forget_unsubscribed(self, present) -> list[str]:
        """Forget the recorders that were seen subscribed and are no longer (`present`:
        names of the nodes subscribed now); returns the forgotten. One not seen subscribed
        yet is kept: its progress can arrive before the graph shows its subscription (a
        loaded machine forgot a recorder 0.5 s into a run that way, and the source then ran
        without backpressure)."""
        present = set(present)
        self._seen |= present
        return self.keep_only(present | (set(self._written) - self._seen))

    def keep_only(self, present) -> list[str]:
        """Forget the recorders not in `present` (names of the nodes still subscribed: one
        that has gone must not hold the source forever); returns the forgotten."""
        gone = [name for name in self._written if name not in set(present)]
        for name in gone:
            del self._written[name]
            self._topics.pop(name, None)
        if gone and not self._written:
            self.active = False      # every recorder has gone: nobody left to wait for
        return gone

    def slowest(self) -> int | None:
        """The slowest recorder's newest written sample (None until `recorders` reported)."""
        if len(self._written) < self.recorders:
            return None
        return min(self._written.values())

    def allows(self, sample_index: int) -> bool:
        """May the source hand sample `sample_index` on now?"""
        if not self.active:
            return True
        slowest = self.slowest()
        written = -1 if slowest is None else slowest
        if sample_index - written <= self.lead_samples:
            return True
        self.refusals += 1
        return False
