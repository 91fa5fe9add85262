"""The bridge's logic without ROS: sensor frames in -> calibrated samples; commands -> volts.

BridgeEngine is fed by the node (or a test) with
  * on_sensor(frame, arrival_ns, now_s): a decoded sensor frame -> (Sample or None, outputs)
  * on_command(stamp_ns, force, safe_state, now_s): a controller command -> outputs
  * on_tick(now_s): the lockstep hold timeout -> outputs
  * reject(reason): a datagram the protocol refused (counted, dropped)
and returns Output tuples (answered sequence, session, volts, flags) for the backend to
write. Every decision is counted in `counters` (see status()).

Start-up: the first `bias_window` samples are averaged with the outputs held at zero (each
answered at once with zeros and the BIAS flag); they are not published. Then the offsets
are replaced by the window means and samples are published.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import NamedTuple

import numpy as np

from iso_controller.topics import sample_stamp_ns

from . import protocol
from .calibration import BiasEstimator, Calibration
from .safety import CommandRefused, OutputLimiter, StreamMonitor, Watchdog, check_command

__all__ = ['Backlog', 'BridgeConfig', 'BridgeEngine', 'Output', 'Sample', 'STATES']

#: Bridge states, as reported on status and diagnostics.
STATES = ('waiting', 'bias', 'running', 'watchdog', 'silent')

# Recent stamps kept to map a command's stamp back to its sample (s of samples).
_STAMP_HISTORY = 4096
_ANSWER_CACHE = 64


@dataclasses.dataclass(frozen=True)
class BridgeConfig:
    """Bridge settings. sample_rate_hz: nominal sample rate, Hz (stamps in 'sequence' mode,
    slew limit per sample); watchdog_samples: samples without a fresh command before the
    outputs go to zero; slew_limit_v_per_s: output slew limit, V/s (0: none);
    late_threshold_s: a frame arriving this much behind the target's clock is late (0: off);
    command_timeout_s: lockstep frame unanswered this long -> answered with a HOLD frame;
    stamp_source: 'target' (stamp = target timestamp + offset) or 'sequence' (stamp =
    sample_stamp_ns(sequence, sample_rate_hz, offset)); stamp_offset_ns: ns;
    sequence_jump_samples: a sequence more than this many samples ahead is taken for a
    corrupt one (dropped) unless the next frame continues from it (then the stream
    resynchronises there)."""

    sample_rate_hz: float = 1000.0
    watchdog_samples: int = 20
    slew_limit_v_per_s: float = 0.0
    late_threshold_s: float = 0.0
    command_timeout_s: float = 0.05
    stamp_source: str = 'target'
    stamp_offset_ns: int = 0
    bias_window: int | None = None      # None: the calibration file's
    sequence_jump_samples: int = 10000

    def check(self) -> None:
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            raise ValueError(f'sample_rate_hz must be positive, got {self.sample_rate_hz}')
        if self.watchdog_samples < 1:
            raise ValueError(f'watchdog_samples must be >= 1, got {self.watchdog_samples}')
        if self.stamp_source not in ('target', 'sequence'):
            raise ValueError(f"stamp_source must be 'target' or 'sequence', got "
                             f'{self.stamp_source!r}')
        for name in ('slew_limit_v_per_s', 'late_threshold_s', 'command_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be >= 0, got {value}')
        if self.sequence_jump_samples < 1:
            raise ValueError(f'sequence_jump_samples must be >= 1, got '
                             f'{self.sequence_jump_samples}')
        if self.bias_window is not None and self.bias_window < 0:
            raise ValueError(f'bias_window must be >= 0, got {self.bias_window}')


class Sample:
    """One calibrated sample: stamp ns, leg forces N, plate accelerations (m/s^2, rad/s^2),
    the force the actuators held over the interval ending at it (N), saturation.

    A plain class with slots, not a dataclass: one is made per sample on the loop's path,
    and a frozen dataclass costs several times as much to build."""

    __slots__ = ('sequence', 'stamp_ns', 'leg_force', 'base_accel', 'payload_accel',
                 'saturated', 'applied_force', 'session')

    def __init__(self, sequence, stamp_ns, leg_force, base_accel, payload_accel, saturated,
                 applied_force=None, session=0):
        self.sequence, self.stamp_ns = sequence, stamp_ns
        self.leg_force, self.base_accel, self.payload_accel = leg_force, base_accel, \
            payload_accel
        self.saturated = saturated
        self.applied_force = np.zeros(6) if applied_force is None else applied_force
        self.session = session


class Backlog(NamedTuple):
    """BridgeEngine.on_backlog's samples, N rows, oldest first (as Sample's fields)."""

    sequence: np.ndarray
    stamp_ns: np.ndarray
    leg_force: np.ndarray
    base_accel: np.ndarray
    payload_accel: np.ndarray
    applied_force: np.ndarray
    arrival_ns: np.ndarray
    session: int


#: One command frame to send: the sample it answers, the volts, the flags, and the protocol
#: version of the frame it answers (a target gets its answers in the version it speaks).
Output = collections.namedtuple('Output', 'answered_sequence session volts flags version',
                                defaults=(protocol.VERSION,))


class BridgeEngine:
    def __init__(self, calibration: Calibration, config: BridgeConfig = BridgeConfig(),
                 by_stamp: bool = True):
        """by_stamp: commands come with the stamp of the sample they answer (on_command,
        over topics); False when they come by (session, sequence) only (answer(), the
        in-process loop), so no stamp map is kept."""
        config.check()
        self.by_stamp = by_stamp
        self.config = config
        self.file_calibration = calibration
        self.calibration = calibration
        self.bias = BiasEstimator(calibration, config.bias_window)
        self.monitor = StreamMonitor(int(config.late_threshold_s * 1e9),
                                     config.sequence_jump_samples)
        self.watchdog = Watchdog(config.watchdog_samples)
        self.limiter = OutputLimiter(calibration.output_low, calibration.output_high,
                                     config.sample_rate_hz, config.slew_limit_v_per_s)
        self._stamps: collections.OrderedDict[int, tuple] = collections.OrderedDict()
        self._answers: collections.OrderedDict[tuple, Output] = collections.OrderedDict()
        self._awaiting = None          # (session, sequence, arrival s) of the unanswered frame
        self.last_answered = None      # (session, sequence) of the newest answer sent
        self.last_applied = None       # (session, sequence) of the newest command applied
        self.newest = None             # (session, sequence) of the newest accepted frame
        self.version = protocol.VERSION   # of the newest accepted frame: answers speak it
        self._last_sample = None       # ((session, sequence), Sample) last published
        # What the outputs held when the previous frame arrived: a free-running target
        # applies the newest command it has at its tick n over [n, n+1), so frame n+1's
        # interval was driven by what we had sent before frame n arrived.
        self._held_at_previous = None
        self._newtons_sent: dict[int, tuple] = {}   # id(volts) -> (volts, N): _command
        # read per frame: as plain attributes (every calibration the engine takes, with
        # other offsets, has the file's channels)
        self._channels = calibration.channel_count
        self._outputs = calibration.output_count
        self._target_stamps = config.stamp_source == 'target'
        self._stamp_offset_ns = int(config.stamp_offset_ns)
        self.saturated_channels = np.zeros(calibration.channel_count, dtype=np.int64)
        self.counters = collections.Counter()
        for reason in protocol.REJECT_REASONS:
            self.counters['rejected_' + reason] = 0
        self.last_refusal = ''
        self.last_frame_s = None        # when the newest valid frame came (time.monotonic s)

    # -- state ----------------------------------------------------------------------------
    @property
    def bias_done(self) -> bool:
        return self.bias.done

    @property
    def state(self) -> str:
        if self.newest is None:
            return 'waiting'
        if not self.bias.done:
            return 'bias'
        return 'watchdog' if self.watchdog.tripped else 'running'

    def reject(self, reason: str) -> None:
        """A datagram the protocol refused: count it (by reason) and drop it."""
        self.counters['frames_received'] += 1
        self.counters['rejected'] += 1
        self.counters['rejected_' + reason] += 1

    # -- sensor path ----------------------------------------------------------------------
    def _stamp(self, frame) -> int:
        if self._target_stamps:
            return int(frame.timestamp_ns) + self._stamp_offset_ns
        return sample_stamp_ns(frame.sequence, self.config.sample_rate_hz,
                               self._stamp_offset_ns)

    def on_sensor(self, frame: protocol.SensorFrame, arrival_ns: int, now_s: float,
                  answer_follows: bool = False):
        """A decoded sensor frame -> (Sample to publish or None, [Output]).

        answer_follows: the caller answers this frame, or a newer one it already holds, at
        once (the in-process loop, for every frame of a wake-up: it answers the newest): a
        tripped watchdog then answers nothing. Otherwise a loop back from a stall longer
        than the watchdog finds every frame of its backlog answered, the newest too, its own
        answer refused as a second one, and never commands again while it is behind by more
        than the watchdog (what kept 10 kHz at zero answers in a 1 s standing queue). The
        older frames get no zero either: it would reach the target a few microseconds
        before the newest frame's command, which supersedes it, and a backlog of a thousand
        frames cost a thousand datagrams (7 ms at 10 kHz: most of the time to catch up).
        The target's own watchdog covers a loop that does not come back."""
        c = self.counters
        c['frames_received'] += 1
        # What the target held over the interval that ended with this frame, as leg forces
        # for the controller's r. Protocol v2 reads it back (measured); v1 has no read-back,
        # so it is inferred: lockstep, the answer to the previous frame (the newest volts
        # sent); free-running, what was newest when the previous frame arrived (see
        # _held_at_previous).
        held_now = self.limiter.last
        if frame.values.size != self._channels:
            self.reject('wrong_channel_count')
            c['frames_received'] -= 1
            return None, []
        lockstep = bool(frame.flags & protocol.FLAG_LOCKSTEP)
        verdict = self.monitor.accept(frame.session, frame.sequence, frame.timestamp_ns,
                                      arrival_ns, lockstep)
        if not verdict.accepted:
            c[verdict.reason] += 1
            cached = self._answers.get((frame.session, frame.sequence)) \
                if verdict.reason == 'duplicate' else None
            if cached is not None:      # the target lost our answer: send it again (only for
                #                          a repeat of the newest frame: an old answer
                #                          resent after a newer one would be applied stale)
                c['commands_resent'] += 1
                return None, [cached]
            last = self._last_sample
            if (self.by_stamp and verdict.reason == 'duplicate' and lockstep
                    and last is not None and last[0] == (frame.session, frame.sequence)):
                # A lockstep target resends a frame nobody answered: the controller may
                # have missed the sample (not yet matched on DDS), and the target waits
                # for it, so publish it again (the controller answers a repeat of a
                # sample it already has with the same command). In-process (by_stamp
                # False) the loop already has the frame and answers it: nothing to repeat.
                c['samples_republished'] += 1
                return last[1], []
            return None, []
        readback = frame.applied_v
        if readback is not None and readback.size == self._outputs:
            held_v = readback
            c['readback_samples'] += 1
        else:
            held_v = held_now if lockstep or self._held_at_previous is None \
                else self._held_at_previous
        self._held_at_previous = held_now
        held = self.newtons_of(held_v)
        self.version = frame.version
        if verdict.restarted or verdict.resynchronised:
            self._stamps.clear()
            self._answers.clear()
            self.last_answered = None
            self.last_applied = None
            self._awaiting = None
            self._last_sample = None
        if verdict.restarted:
            # A restarted target may come back with other offsets (another amplifier
            # setting, a re-zeroed charge amplifier): estimate the bias again, outputs at
            # zero meanwhile, and publish nothing measured with the old offsets.
            self.bias = BiasEstimator(self.file_calibration, self.config.bias_window)
            self.calibration = self.file_calibration
            self.watchdog.restart()
            self.limiter.zero()
            c['bias_restarts'] += 1
        c['frames_accepted'] += 1
        self.last_frame_s = now_s
        self.newest = (frame.session, frame.sequence)
        raw = frame.values
        saturated = self.calibration.saturated_if_any(raw)
        any_saturated = saturated is not None
        if any_saturated:
            c['saturated_samples'] += 1
            self.saturated_channels += saturated
        if not self.bias.done:
            self.bias.add(raw)
            if self.bias.done:
                self.calibration = self.file_calibration.with_offsets(self.bias.offsets())
            return None, [self._answer(frame.session, frame.sequence, self.limiter.zero(),
                                       protocol.FLAG_BIAS)]
        physical = self.calibration.to_physical(raw)
        stamp = self._stamp(frame)
        if self.by_stamp:
            self._stamps[stamp] = (frame.session, frame.sequence)
            if len(self._stamps) > _STAMP_HISTORY:
                self._stamps.popitem(last=False)
        outputs = []
        if self.watchdog.sample(frame.sequence) and not answer_follows:
            # No fresh command for watchdog_samples samples: zero, answered at once.
            outputs.append(self._answer(frame.session, frame.sequence, self.limiter.zero(),
                                        protocol.FLAG_WATCHDOG | protocol.FLAG_SAFE))
            c['watchdog_zero_outputs'] += 1
            self._awaiting = None
        elif lockstep:
            # Only a lockstep target waits for an answer; a free-running one holds its
            # output itself, so it gets no HOLD frame from us.
            self._awaiting = (frame.session, frame.sequence, now_s)
        c['samples_published'] += 1
        sample = Sample(frame.sequence, stamp, physical[0:6], physical[6:12], physical[12:18],
                        any_saturated, held, frame.session)
        self._last_sample = ((frame.session, frame.sequence), sample)
        return sample, outputs

    def on_backlog(self, frames, arrivals_ns, now_s: float):
        """Frames that the caller answers a newer one of at once (the in-process loop's
        backlog after a stall: on_sensor with answer_follows for each) -> a Backlog of
        their samples as arrays, the same decisions and counts as frame by frame in a few
        array operations; or None, changing nothing, where a frame needs on_sensor's care
        (call it for each then): another session, a duplicate, out of order or wild jump,
        a read-back, lockstep, the late check, the bias window, another channel count, or
        a stamp map to keep (by_stamp)."""
        c = self.counters
        session = self.monitor.session
        if self.by_stamp or not self.bias.done or not frames:
            return None
        for frame in frames:
            if (frame.session != session or frame.flags & protocol.FLAG_LOCKSTEP
                    or frame.applied_v is not None or frame.values.size != self._channels):
                return None
        sequence = np.fromiter((f.sequence for f in frames), np.int64, len(frames))
        if not self.monitor.accept_run(session, sequence):
            return None
        n = len(frames)
        c['frames_received'] += n
        c['frames_accepted'] += n
        c['samples_published'] += n
        # held: the first frame's as on_sensor has it, the others' what is held now (no
        # answer is sent meanwhile)
        held_now = self.limiter.last
        first = held_now if self._held_at_previous is None else self._held_at_previous
        self._held_at_previous = held_now
        held = np.empty((n, 6))
        held[0] = self.newtons_of(first)
        held[1:] = self.newtons_of(held_now)
        self.version = frames[-1].version
        self.last_frame_s = now_s
        self.newest = (session, int(sequence[-1]))
        raw = np.array([f.values for f in frames])
        saturated = np.abs(raw) >= self.calibration.saturation_v
        rows = saturated.any(axis=1)
        if rows.any():
            c['saturated_samples'] += int(rows.sum())
            self.saturated_channels += saturated.sum(axis=0)
        physical = (raw - self.calibration.offsets) @ self.calibration.A.T
        self.watchdog.sample(int(sequence[-1]))     # monotone: the newest decides
        return Backlog(sequence, np.array([self._stamp(f) for f in frames], np.int64),
                       physical[:, 0:6], physical[:, 6:12], physical[:, 12:18], held,
                       np.asarray(arrivals_ns, np.int64), session)

    def on_tick(self, now_s: float):
        """Answer a frame no command came for within command_timeout_s (lockstep would
        stall): the previous output is held (HOLD). Returns [Output]."""
        waiting = self._awaiting
        if waiting is None or self.config.command_timeout_s <= 0:
            return []
        if now_s - waiting[2] < self.config.command_timeout_s:
            return []
        self._awaiting = None
        self.counters['commands_missed'] += 1
        return [self._answer(waiting[0], waiting[1], self.limiter.last.copy(),
                             protocol.FLAG_HOLD)]

    # -- command path ---------------------------------------------------------------------
    def on_command(self, stamp_ns: int, force, safe_state: bool, now_s: float):
        """A controller command (stamp of the sample it answers, leg forces N) -> [Output]."""
        c = self.counters
        c['commands_received'] += 1
        key = self._stamps.get(int(stamp_ns))
        if key is None:
            c['commands_unmatched'] += 1
            return []
        return self._command(key, force, safe_state)

    def answer(self, session: int, sequence: int, force, safe_state: bool):
        """The in-process loop's command for the sample (session, sequence) it read, with no
        stamp in between (the sample's identity is the target's own) -> [Output]."""
        self.counters['commands_received'] += 1
        return self._command((session, sequence), force, safe_state)

    def _command(self, key, force, safe_state: bool):
        c = self.counters
        try:
            force = check_command(force, 6)
        except CommandRefused as exc:
            c['commands_refused'] += 1
            self.last_refusal = str(exc)
            return []
        if self.newest is None or key[0] != self.newest[0]:
            c['commands_stale'] += 1      # another session's sample
            return []
        answered = self.last_answered
        if answered is not None and key[0] == answered[0] and key[1] <= answered[1]:
            # One answer per sample: this sample, or a newer one, already has its answer
            # (a command, or the bridge's own BIAS, WATCHDOG or HOLD). Not sent, so a
            # target never sees a second, contradicting answer; but the controller is
            # alive, so the watchdog re-arms and the next sample is commanded again.
            c['commands_stale'] += 1
            if self.bias.done:
                self.watchdog.fresh(key[1])
            return []
        if key[1] != self.newest[1]:
            c['commands_late'] += 1       # a newer sample is already in: still applied
        self.watchdog.fresh(key[1])
        if self._awaiting is not None and self._awaiting[1] <= key[1]:
            self._awaiting = None
        if safe_state:       # SAFE means zero at the outputs, whatever forces came with it
            volts, flags = self.limiter.zero(), protocol.FLAG_SAFE
        else:
            volts, flags = self.limiter.apply(self.calibration.newtons_to_volts(force)), 0
            if not self.limiter.limited:
                # What these volts hold is `force` (up to rounding): the next frames' held
                # force, without converting back (on_sensor).
                self._remember_newtons(volts, force)
        c['commands_applied'] += 1
        self.last_applied = key
        return [self._answer(key[0], key[1], volts, flags)]

    def newtons_of(self, volts) -> np.ndarray:
        """The leg forces, N, that output volts the engine sent hold (treat as read-only):
        the frames' held force, the loop's record of what the target holds. Converted once
        per output array, not once per frame or missed sample."""
        known = self._newtons_sent.get(id(volts))
        if known is not None and known[0] is volts:
            return known[1]
        return self._remember_newtons(volts, self.calibration.volts_to_newtons(volts))

    def _remember_newtons(self, volts, newtons):
        """Keep the force that `volts` (an output sent) hold; the three newest are kept (a
        free-running frame's held output is the one before the newest; a backlog's frames
        all hold the same one). Returns newtons."""
        sent = self._newtons_sent
        sent[id(volts)] = (volts, newtons)      # the array kept too: its id stays its own
        if len(sent) > 3:
            del sent[next(iter(sent))]
        return newtons

    def _answer(self, session, sequence, volts, flags) -> Output:
        out = Output(sequence, session, volts, flags, self.version)
        self.last_answered = (session, sequence)
        self._answers[(session, sequence)] = out
        if len(self._answers) > _ANSWER_CACHE:
            self._answers.popitem(last=False)
        self.counters['commands_sent'] += 1
        return out

    def answer_to(self, session: int, sequence: int):
        """The Output sent for sample (session, sequence), if it is still in the answer
        cache (the last 64), else None."""
        return self._answers.get((session, sequence))

    def held_output(self):
        """The newest Output sent: what a free-running target holds now (None before any)."""
        return None if self.last_answered is None else self._answers.get(self.last_answered)

    def hold_deadline(self) -> float | None:
        """When (time.monotonic s) the unanswered lockstep frame gets its HOLD, or None."""
        if self._awaiting is None or self.config.command_timeout_s <= 0:
            return None
        return self._awaiting[2] + self.config.command_timeout_s

    def safe_outputs(self):
        """[Output] driving the outputs to zero at shutdown: SAFE|FINAL for the newest frame
        (already answered, most likely: a target applies a SAFE answer whatever its
        answered_sequence, docs/udp_protocol.md); [] before any frame."""
        if self.newest is None:
            return []
        return [self._answer(self.newest[0], self.newest[1], self.limiter.zero(),
                             protocol.FLAG_SAFE | protocol.FLAG_FINAL)]

    # -- reporting ------------------------------------------------------------------------
    @property
    def silence_bound_s(self) -> float:
        """How long without a frame makes the target silent: the watchdog's bound, s."""
        return self.watchdog.limit / self.config.sample_rate_hz

    def silent_s(self, now_s: float | None) -> float:
        """Time since the newest valid frame, s (0 before any, or without a time)."""
        if now_s is None or self.last_frame_s is None:
            return 0.0
        return max(0.0, now_s - self.last_frame_s)

    def status(self, now_s: float | None = None) -> dict:
        """Counters and state as plain data (for BridgeStatus and /diagnostics). With
        now_s (time.monotonic) a target that sent nothing for longer than the watchdog's
        bound is 'silent'."""
        c = self.counters
        m = self.monitor
        silent = self.silent_s(now_s)
        return {
            'state': 'silent' if silent > self.silence_bound_s else self.state,
            'silent_s': round(silent, 3),
            'frames_received': c['frames_received'],
            'frames_accepted': c['frames_accepted'],
            'samples_published': c['samples_published'],
            'rejected': c['rejected'],
            **{'rejected_' + r: c['rejected_' + r] for r in protocol.REJECT_REASONS},
            'duplicate_frames': m.duplicates,
            'out_of_order_frames': m.out_of_order,
            'missing_samples': m.gaps,
            'sequence_gaps': m.gap_events,
            'late_frames': m.late,
            'session_restarts': m.restarts,
            'sequence_jumps': m.jumps,
            'sequence_jumps_dropped': m.suspect_jumps,
            'bias_restarts': c['bias_restarts'],
            'readback_samples': c['readback_samples'],
            'protocol_version': self.version,
            'saturated_samples': c['saturated_samples'],
            'saturated_channels': [self.calibration.names[i]
                                   for i in np.flatnonzero(self.saturated_channels)],
            'samples_republished': c['samples_republished'],
            'commands_received': c['commands_received'],
            'commands_applied': c['commands_applied'],
            'commands_refused': c['commands_refused'],
            'commands_unmatched': c['commands_unmatched'],
            'commands_stale': c['commands_stale'],
            'commands_late': c['commands_late'],
            'commands_missed': c['commands_missed'],
            'commands_resent': c['commands_resent'],
            'commands_sent': c['commands_sent'],
            'watchdog_active': self.watchdog.tripped,
            'watchdog_trips': self.watchdog.trips,
            'samples_since_command': self.watchdog.since_command,
            'outputs_clipped': self.limiter.clipped,
            'outputs_slew_limited': self.limiter.slew_limited,
            'bias_done': self.bias.done,
            'bias_samples': self.bias.count,
            'channel_offsets_v': [float(v) for v in self.calibration.offsets],
            'last_sequence': -1 if self.newest is None else int(self.newest[1]),
            'last_output_v': [float(v) for v in self.limiter.last],
            'last_refusal': self.last_refusal,
        }
