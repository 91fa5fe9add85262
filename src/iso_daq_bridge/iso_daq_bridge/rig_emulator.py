"""iso_rig_emulator: a real-time target on loopback, the core plant behind it.

Speaks the bridge's UDP protocol (iso_daq_bridge.protocol, docs/udp_protocol.md) on
127.0.0.1 only: sends sensor frames of raw volts (the leg forces and plate accelerations of
the core's plant stepper, core/simulated_rig.py, through the inverse of a calibration, plus
optional noise), receives command frames of output volts and applies them as leg forces.
The stepper is the one the offline loop and the simulator node use; this module adds only
the volt conversion and the UDP.

Sample timing is the offline loop's (core/simulate.py, _simulate_stepwise): the frame of
sample n carries f_s[n] = f[n-1] - r[n] (the force applied over the previous interval) and
the accelerometers' interval means ending at t_n; the force applied over [n, n+1) is
  * lockstep: the command answering n (frame n+1 is sent only after it arrived; frame n
    is sent again after --resend-timeout-s): the offline loop with no extra delay, at any
    sample rate, whatever the machine's speed;
  * realtime: a free-running clock at the sample rate; the newest command that arrived by
    tick n+1 is held (zero-order hold) over [n+1, n+2), so a command answering n in time
    adds one sample of delay (loop_delay_samples = 1). Commands for n that are not in by
    tick n+1 count as missing (and as late if they come later).

Realtime schedule: tick n is at start + round(n * 1e9 / fs) ns on the perf counter
(CLOCK_MONOTONIC), an absolute schedule that never drifts. Frame n is computed ahead (the
plant is exact per sample) and sent at its tick: the emulator sleeps in select() (woken by
arriving commands) until --spin-us before the tick, then busy-waits, polling the socket
(the process's timer slack is set to 1 us so that a sleep ends when asked). A
send more than one period late counts an overrun; the schedule is kept (the next frames go
out as soon as they can until it is met again), never reset, and no sample is skipped:
the plant advances every sample. Its own schedule error (the lateness of every send
against its tick) is in the statistics, so a benchmark can tell its figures from the
loop's. Arrival times of commands are the kernel's receive stamps (SO_TIMESTAMPNS, moved
onto the perf counter), so the emulator's own wake-up latency is not counted against the
loop; "by tick n+1" compares that stamp with the tick.

Watchdog (realtime, --watchdog-samples N, 0: off): when no new command has arrived for N
ticks the outputs go to zero, as a real target's hardware watchdog does when the
controller process dies; the next new command resumes them. It is armed by the first
command (a controller that starts late does not trip it) and counts its trips.

Protocol (--protocol-version, default 2): version 2 frames carry the read-back of the
output volts held over the interval ending at the sample, so the bridge reports the force
really applied; version 1 frames do not (the bridge infers it). Either way the target side
keeps docs/udp_protocol.md's rules: an answer is applied only if it answers a newer sample
than the last one applied, except that a SAFE answer (the bridge's final SAFE|FINAL at
shutdown among them) is applied whatever sample it answers, and means zero at the outputs.

--log FILE.npz writes every sample (see _Log) so the physics can be compared with the
offline core loop; --stats-json FILE writes the summary (see Emulator.summary) at exit.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import struct
import sys
import time

import numpy as np

from iso_controller.core.excitation import AXES, KINDS, AxisExcitation, BaseExcitation
from iso_controller.core.rig import RigError, default_rig, load_rig
from iso_controller.core.simulated_rig import SimulatedRig
from iso_controller.topics import sample_stamp_ns
from . import protocol
from .calibration import CalibrationError, load_calibration

LOOPBACK = '127.0.0.1'
#: Busy-wait this long before a tick by default, us: a sleep is not kept to better than
#: tens of microseconds under load (scheduler wake-up), too coarse for 10 kHz.
SPIN_US = 150.0
#: Linux socket option for nanosecond kernel receive stamps (CLOCK_REALTIME), not exported
#: by Python's socket module; the control message carries a struct timespec.
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct('@qq')


def _default_calibration() -> str:
    from pathlib import Path
    from ament_index_python.packages import get_package_share_directory
    return str(Path(get_package_share_directory('iso_daq_bridge')) / 'config'
               / 'calibration_default.yaml')


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog='iso_rig_emulator', description=__doc__.split('\n')[0])
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--rate-hz', type=float, default=1000.0, help='sample rate, Hz')
    p.add_argument('--rig', help='rig file (default: the default rig)')
    p.add_argument('--calibration', help='calibration file: the true channel gains and '
                   'offsets of the emulated sensors (default: the installed default)')
    p.add_argument('--bridge-port', type=int, default=47100,
                   help='UDP port of the bridge on 127.0.0.1')
    p.add_argument('--port', type=int, default=0, help='own UDP port on 127.0.0.1 (0: any)')
    p.add_argument('--excitation', choices=KINDS, default='none')
    p.add_argument('--axis', choices=AXES, default='z')
    p.add_argument('--amplitude', type=float, default=0.1, help='m/s^2 or rad/s^2')
    p.add_argument('--frequency-hz', type=float, default=10.0, help='sine frequency')
    p.add_argument('--start-hz', type=float, default=0.0, help='sweep start / random low edge')
    p.add_argument('--end-hz', type=float, default=400.0, help='sweep end / random high edge')
    p.add_argument('--duration-s', type=float, default=1.0, help='sweep period')
    p.add_argument('--step-time-s', type=float, default=0.0)
    p.add_argument('--seed', type=int, default=0, help='random excitation seed')
    p.add_argument('--excitation-file', help='YAML mapping axis (x y z rx ry rz) -> '
                   'AxisExcitation fields (kind, amplitude, frequency_hz, start_hz, end_hz, '
                   'duration_s, step_time_s, seed), for several axes at once; replaces '
                   '--excitation/--axis/...')
    p.add_argument('--noise-v', type=float, default=0.0,
                   help='std of Gaussian noise added to every input channel, V')
    p.add_argument('--noise-seed', type=int, default=1)
    p.add_argument('--samples', type=int, default=0, help='stop after this many (0: never)')
    p.add_argument('--resend-timeout-s', type=float, default=0.02,
                   help='lockstep: resend a frame unanswered this long')
    p.add_argument('--session', type=int, default=None, help='session id (default random)')
    p.add_argument('--log', help='write every sample to this .npz at exit')
    p.add_argument('--stats-json', help='write the summary statistics (JSON) to this file '
                   'at exit')
    p.add_argument('--spin-us', type=float, default=SPIN_US,
                   help='realtime: busy-wait (polling the socket) this long before each '
                   'tick, sleeping before that, us')
    p.add_argument('--protocol-version', type=int, choices=protocol.VERSIONS,
                   default=protocol.VERSION, help='protocol version of the frames sent '
                   '(2: with the read-back of the applied outputs)')
    p.add_argument('--watchdog-samples', type=int, default=20,
                   help='realtime: zero the outputs after this many samples without a new '
                   'command, until one comes (0: off)')
    args = p.parse_args(argv)
    if not (args.rate_hz > 0 and np.isfinite(args.rate_hz)):
        p.error('--rate-hz must be positive')
    if args.noise_v < 0 or args.resend_timeout_s <= 0 or args.samples < 0 \
            or args.watchdog_samples < 0 or not args.spin_us >= 0:
        p.error('--noise-v >= 0, --resend-timeout-s > 0, --samples >= 0, '
                '--watchdog-samples >= 0, --spin-us >= 0')
    return args


def excitation_axes(args) -> dict:
    """{axis: AxisExcitation} from --excitation-file, or from --excitation/--axis/..."""
    if args.excitation_file:
        import yaml
        try:
            with open(args.excitation_file) as f:
                data = yaml.safe_load(f) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f'--excitation-file {args.excitation_file}: {exc}') from None
        if not isinstance(data, dict) or not set(data) <= set(AXES):
            raise ValueError(f'--excitation-file {args.excitation_file}: a mapping with keys '
                             f'among {list(AXES)} expected')
        try:
            return {axis: AxisExcitation(**fields) for axis, fields in data.items()}
        except TypeError as exc:
            raise ValueError(f'--excitation-file {args.excitation_file}: {exc}') from None
    if args.excitation == 'none':
        return {args.axis: AxisExcitation()}
    return {args.axis: AxisExcitation(
        args.excitation, args.amplitude, frequency_hz=args.frequency_hz,
        start_hz=args.start_hz, end_hz=args.end_hz, duration_s=args.duration_s,
        step_time_s=args.step_time_s, seed=args.seed)}


class _Log:
    """Per-sample record in preallocated arrays, one row per sample n: nothing is allocated
    per sample (10 kHz for 60 s is 600 000 rows; about 35 bytes a row, 400 with --log).
    With a known --samples the arrays are allocated once, before the first tick; otherwise
    in blocks of BLOCK rows.

    Always kept (the statistics come from them):
      send_ns            perf-counter time (ns) of the first send of frame n (-1: not sent)
      first_arrival_ns   arrival (ns, perf-counter clock, kernel stamp where available) of
                         the first command answering n, on time or late (-1: none)
      answered           a command answering n was applied over [n, n+1) in lockstep, or
                         arrived by tick n+1 in realtime
      command_sequence   the sequence the newest command received by tick n answered, the
                         one held over [n, n+1) (-1: none yet)
      watchdog           realtime: the watchdog held the outputs at zero over [n, n+1)
      flags              flags of the command answering n in lockstep; in realtime of the
                         newest command received by tick n+1
    With --log also the physics: base_accel_input a[n] (6); base_accel (6, the reading);
    payload_accel (6); sensor_force f_s[n] (6, N); raw (channels, V, as sent); applied_v
    (outputs, V over [n, n+1)); applied_force (6, N over [n, n+1)). `sequence` is n.
    """

    BLOCK = 1 << 16
    TIMING = (('send_ns', (), np.int64, -1), ('first_arrival_ns', (), np.int64, -1),
              ('answered', (), bool, False), ('command_sequence', (), np.int64, -1),
              ('watchdog', (), bool, False), ('flags', (), np.int32, 0))

    def __init__(self, samples: int, physics: bool, channels: int, outputs: int):
        self.columns = list(self.TIMING)
        if physics:
            # Not filled (np.empty): every row up to the count is written, and untouched
            # pages cost nothing until the run reaches them, instead of a pause per block.
            self.columns += [(name, (6,), float, None) for name in
                             ('base_accel_input', 'base_accel', 'payload_accel',
                              'sensor_force')]
            self.columns += [('raw', (channels,), np.float32, None),
                             ('applied_v', (outputs,), float, None),
                             ('applied_force', (6,), float, None)]
        self.physics = physics
        self.block = samples if samples else self.BLOCK
        self.blocks = []

    def at(self, n: int):
        """(the block's arrays, row in it) of sample n, allocating as needed."""
        b, i = divmod(n, self.block)
        while b >= len(self.blocks):
            self.blocks.append({
                name: np.empty((self.block,) + shape, dtype=dtype) if fill is None else
                np.full((self.block,) + shape, fill, dtype=dtype)
                for name, shape, dtype, fill in self.columns})
        return self.blocks[b], i

    def arrays(self, count: int) -> dict:
        """Every column over samples 0..count-1, and `sequence`."""
        out = {}
        for name, shape, dtype, _ in self.columns:
            parts = [block[name] for block in self.blocks]
            out[name] = np.concatenate(parts)[:count] if parts else \
                np.zeros((0,) + shape, dtype=dtype)
        out['sequence'] = np.arange(count, dtype=np.int64)
        return out


def _percentiles_us(values_ns, keys=('p50', 'p99', 'max')) -> dict | None:
    """{p50, p99, max} of values in ns, as us (None if there are none)."""
    if values_ns.size == 0:
        return None
    v = values_ns.astype(float) / 1e3
    got = {'p50': np.percentile(v, 50), 'p99': np.percentile(v, 99), 'max': v.max()}
    return {k: round(float(got[k]), 3) for k in keys}


class Emulator:
    """The emulated target: the core rig stepper behind a calibration and a UDP socket."""

    def __init__(self, args):
        self.args = args
        rig = load_rig(args.rig) if args.rig else default_rig()
        self.rig = SimulatedRig(rig, args.rate_hz,
                                BaseExcitation(excitation_axes(args), args.rate_hz))
        self.calibration = load_calibration(args.calibration or _default_calibration())
        self.rng = np.random.default_rng(args.noise_seed)
        self.session = args.session if args.session is not None else \
            int.from_bytes(os.urandom(4), 'little')
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, args.port))
        self.sock.setblocking(False)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.kernel_stamps = sys.platform.startswith('linux')
        except OSError:
            self.kernel_stamps = False        # arrival = when this process read it
        self.bridge = (LOOPBACK, args.bridge_port)
        self.channels = self.calibration.output_count
        # volts -> newtons once per command: a matrix product, not a solve, at 10 kHz
        self.newtons_per_volt = np.linalg.inv(self.calibration.output_matrix)
        self.spin_ns = int(args.spin_us * 1e3)
        self.log = _Log(args.samples, bool(args.log), self.calibration.channel_count,
                        self.channels)
        self.stats = {'resent': 0, 'commands': 0, 'rejected': 0, 'stale': 0,
                      'watchdog_trips': 0}
        self.count = 0            # samples fully recorded (row and plant step done)
        self.sent = 0             # frames sent (0..sent-1)
        self.start_ns = None      # perf-counter time of tick 0 (realtime)
        self._pending = []        # (arrival ns, CommandFrame) received, not yet taken
        self.held_v = np.zeros(self.channels)   # volts held over the last interval (read-back)

    # -- plant and frames ---------------------------------------------------------------
    def frame(self, n: int, lockstep: bool) -> bytes:
        """Sensor frame of sample n (the rig's current sample), its physics logged."""
        rig = self.rig
        assert rig.index == n
        reading = rig.reading()
        raw = self.calibration.to_raw(reading.leg_force, reading.base_accel,
                                      reading.payload_accel)
        if self.args.noise_v > 0:
            raw = raw + self.rng.normal(0.0, self.args.noise_v, raw.size)
        block, i = self.log.at(n)
        if self.log.physics:
            block['base_accel_input'][i] = rig.base_accel_input
            block['base_accel'][i] = reading.base_accel
            block['payload_accel'][i] = reading.payload_accel
            block['sensor_force'][i] = reading.leg_force
            block['raw'][i] = raw
        version = self.args.protocol_version
        return protocol.encode_sensor(n, sample_stamp_ns(n, self.args.rate_hz), raw,
                                      self.session,
                                      protocol.FLAG_LOCKSTEP if lockstep else 0, version,
                                      self.held_v if version >= 2 else None)

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.bridge)
        except OSError:
            pass      # nobody listening yet (ICMP): the resend or the next tick goes again

    def hold(self, n: int, volts, force) -> None:
        """Log what the actuators hold over [n, n+1) and step the plant under it."""
        if self.log.physics:
            block, i = self.log.at(n)
            block['applied_v'][i] = volts
            block['applied_force'][i] = force
        self.rig.apply(force)
        self.held_v = volts
        self.count = n + 1

    # -- commands -------------------------------------------------------------------------
    def drain(self) -> None:
        """Read every datagram waiting on the socket (never blocks); keep valid commands of
        this session with their arrival time, count the others."""
        sock, channels = self.sock, self.channels
        while True:
            try:
                data, ancillary, _, _ = sock.recvmsg(2048, 64)
            except BlockingIOError:
                return
            except OSError:
                continue
            now = time.perf_counter_ns()
            arrival = now
            if ancillary:
                # The kernel stamp is on CLOCK_REALTIME; the perf counter is CLOCK_MONOTONIC.
                # Their offset moves only by NTP slewing, so reading it now is exact to
                # well under a microsecond.
                seconds, nanoseconds = _TIMESPEC.unpack_from(ancillary[0][2])
                offset = time.time_ns() - time.perf_counter_ns()
                arrival = min(now, seconds * 1_000_000_000 + nanoseconds - offset)
            try:
                frame = protocol.decode_command(data, channels)
            except protocol.ProtocolError:
                self.stats['rejected'] += 1
                continue
            if frame.session != self.session:
                self.stats['stale'] += 1
                continue
            self.stats['commands'] += 1
            self._pending.append((arrival, frame))

    def take(self, by_ns: int | None = None) -> list:
        """The received commands that arrived by by_ns (all if None), oldest first; later
        ones stay for the next tick."""
        pending = self._pending
        if not pending:
            return pending
        if by_ns is None or pending[-1][0] <= by_ns:
            self._pending = []
            return pending
        taken = [p for p in pending if p[0] <= by_ns]
        self._pending = [p for p in pending if p[0] > by_ns]
        return taken

    def first_arrival(self, k: int, arrival: int) -> bool:
        """Note the arrival of an answer to sample k; True if it is the first."""
        block, i = self.log.at(k)
        if block['first_arrival_ns'][i] >= 0:
            return False
        block['first_arrival_ns'][i] = arrival
        return True

    def wait_until(self, deadline_ns: int) -> None:
        """Receive commands until the perf counter reaches deadline_ns: select() while far
        from it (an arriving command wakes it), then poll without blocking."""
        sock, perf, spin = self.sock, time.perf_counter_ns, self.spin_ns
        while True:
            remaining = deadline_ns - perf()
            if remaining <= 0:
                return
            if remaining > spin:
                ready, _, _ = select.select([sock], [], [], (remaining - spin) * 1e-9)
                if ready:
                    self.drain()
            else:
                self.drain()

    # -- modes ----------------------------------------------------------------------------
    def run_lockstep(self):
        total = self.args.samples or None
        timeout_ns = int(self.args.resend_timeout_s * 1e9)
        n = 0
        while total is None or n < total:
            data = self.frame(n, True)
            block, i = self.log.at(n)
            block['send_ns'][i] = sent = time.perf_counter_ns()
            self.send(data)
            self.sent = n + 1
            answer = None
            while answer is None:
                remaining = sent + timeout_ns - time.perf_counter_ns()
                if remaining <= 0:
                    sent = time.perf_counter_ns()
                    self.send(data)
                    self.stats['resent'] += 1
                    continue
                ready, _, _ = select.select([self.sock], [], [], remaining * 1e-9)
                if ready:
                    self.drain()
                for arrival, frame in self.take():
                    if frame.answered_sequence == n and answer is None:
                        self.first_arrival(n, arrival)
                        answer = frame
                    else:
                        self.stats['stale'] += 1
            volts = answer.values.astype(np.float32).astype(float)
            if answer.flags & protocol.FLAG_SAFE:      # SAFE: zero, whatever it carries
                volts = np.zeros(self.channels)
            block['answered'][i] = True
            block['command_sequence'][i] = n
            block['flags'][i] = answer.flags
            self.hold(n, volts, self.newtons_per_volt @ volts)
            n += 1

    def run_realtime(self):
        total = self.args.samples or None
        rate = self.args.rate_hz
        watchdog = self.args.watchdog_samples
        perf = time.perf_counter_ns
        log, stats = self.log, self.stats
        zero_v, zero_f = np.zeros(self.channels), np.zeros(6)
        newest, newest_v, newest_f, newest_flags = -1, zero_v, zero_f, 0
        silent, tripped = 0, False     # ticks without a new command; watchdog state
        _fine_timer_slack()
        data = self.frame(0, False)
        self.start_ns = start = perf()
        n = 0
        while True:
            due = start + round(n * 1e9 / rate)
            self.wait_until(due)
            final = total is not None and n == total   # one more tick judges the last answer
            if not final:
                block, i = log.at(n)
                block['send_ns'][i] = perf()
                self.send(data)
                self.sent = n + 1
            # What arrived by this tick: the commands read while waiting, and any that came
            # in just before it and were not read yet.
            self.drain()
            fresh = False
            for arrival, frame in self.take(due):
                k = frame.answered_sequence
                if k >= n:                   # answers a frame not yet sent by this tick
                    stats['rejected'] += 1
                    continue
                if self.first_arrival(k, arrival) and k == n - 1:
                    kb, ki = log.at(k)
                    kb['answered'][ki] = True
                safe = bool(frame.flags & protocol.FLAG_SAFE)
                if k <= newest and not safe:
                    stats['stale'] += 1
                    continue
                # SAFE wins whatever sample it answers (the bridge's final SAFE at shutdown
                # answers one already answered): zero, whatever it carries.
                newest, newest_v, newest_flags = max(k, newest), frame.values, frame.flags
                if safe:
                    newest_v = zero_v
                newest_f = None
                fresh = True
            if n > 0:
                pb, pi = log.at(n - 1)
                pb['flags'][pi] = newest_flags
            if final:
                break
            if fresh:
                silent = 0
            elif newest >= 0:
                silent += 1
            trip = watchdog > 0 and newest >= 0 and silent >= watchdog
            if trip and not tripped:
                stats['watchdog_trips'] += 1
            tripped = trip
            block['command_sequence'][i] = newest
            if trip:
                block['watchdog'][i] = True
                self.hold(n, zero_v, zero_f)
            else:
                if newest_f is None:
                    newest_f = self.newtons_per_volt @ newest_v
                self.hold(n, newest_v, newest_f)
            n += 1
            if total is None or n < total:
                data = self.frame(n, False)

    def run(self):
        if self.args.mode == 'lockstep':
            self.run_lockstep()
        else:
            self.run_realtime()

    # -- results --------------------------------------------------------------------------
    def summary(self) -> dict:
        """The run's statistics over the samples fully done (JSON-ready).

        answered_within_period + missing = samples; late counts the missing samples whose
        answer came after the next tick. schedule_error_us (realtime): the lateness of every
        send against its tick, us; late_sends: sends more than half a period late;
        overruns: more than a whole period late. round_trip_us: send of n to the first
        answer of n, over the samples that got one (on time or late).
        """
        count = self.count
        a = self.log.arrays(count)
        rate = self.args.rate_hz
        answered = a['answered']
        arrived = a['first_arrival_ns'] >= 0
        out = {'mode': self.args.mode, 'rate_hz': rate, 'samples': count,
               'session': self.session,
               'answered_within_period': int(answered.sum()),
               'missing': int(count - answered.sum()),
               'late': int(np.count_nonzero(arrived & ~answered)),
               'stale': self.stats['stale'], 'rejected': self.stats['rejected'],
               'commands': self.stats['commands'], 'resent': self.stats['resent'],
               'overruns': 0, 'late_sends': 0, 'watchdog_trips': self.stats['watchdog_trips'],
               'watchdog_samples': self.args.watchdog_samples if self.args.mode == 'realtime'
               else 0,
               'watchdog_zeroed_samples': int(a['watchdog'].sum()),
               'schedule_error_us': None,
               'round_trip_us': _percentiles_us(
                   a['first_arrival_ns'][arrived] - a['send_ns'][arrived]),
               'round_trip_count': int(arrived.sum()),
               'first_sequence': 0 if count else None,
               'last_sequence': count - 1 if count else None,
               'first_answered': int(np.flatnonzero(answered)[0]) if answered.any() else None,
               'last_answered': int(np.flatnonzero(answered)[-1]) if answered.any() else None,
               'arrival_clock': 'kernel' if self.kernel_stamps else 'process'}
        if self.args.mode == 'realtime' and count:
            due = self.start_ns + np.rint(np.arange(count) * 1e9 / rate).astype(np.int64)
            lateness = a['send_ns'] - due
            period = 1e9 / rate
            out['schedule_error_us'] = _percentiles_us(lateness)
            out['late_sends'] = int(np.count_nonzero(lateness > 0.5 * period))
            out['overruns'] = int(np.count_nonzero(lateness > period))
        return out

    @staticmethod
    def done_counts(summary: dict) -> dict:
        """The counts for the final `done:` line."""
        keys = ('samples', 'resent', 'commands', 'rejected', 'stale', 'missing', 'late',
                'overruns', 'late_sends', 'watchdog_trips')
        counts = {k: summary[k] for k in keys}
        if summary['schedule_error_us']:
            counts.update({f'schedule_{k}_us': v
                           for k, v in summary['schedule_error_us'].items()})
        return counts

    def save(self, summary: dict) -> None:
        if self.args.stats_json:
            with open(self.args.stats_json, 'w') as f:
                json.dump(summary, f, indent=1)
                f.write('\n')
        if self.args.log:
            flat = {k: v for k, v in summary.items() if isinstance(v, (int, float))}
            for group in ('schedule_error_us', 'round_trip_us'):
                for k, v in (summary[group] or {}).items():
                    flat[f'{group}_{k}'] = v
            np.savez(self.args.log, **self.log.arrays(self.count),
                     sample_rate_hz=self.args.rate_hz, mode=self.args.mode,
                     session=self.session, start_ns=self.start_ns or 0,
                     channel_names=np.array(self.calibration.names),
                     **{'stat_' + k: v for k, v in flat.items()})


def _fine_timer_slack() -> None:
    """Let this process's sleeps end within 1 us of when asked (Linux's default timer
    slack, 50 us, is half a period at 10 kHz). Best effort: elsewhere nothing changes."""
    if not sys.platform.startswith('linux'):
        return
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None):
    args = parse_args(argv)
    try:
        emulator = Emulator(args)
    except (RigError, CalibrationError, ValueError, OSError) as exc:
        print(f'iso_rig_emulator: cannot start: {exc}', file=sys.stderr, flush=True)
        return 2
    signal.signal(signal.SIGTERM, _interrupt)
    print(f'iso_rig_emulator: {args.mode} at {args.rate_hz:g} Hz, session {emulator.session}, '
          f'{emulator.calibration.channel_count} channels, 127.0.0.1:'
          f'{emulator.sock.getsockname()[1]} -> 127.0.0.1:{args.bridge_port}', flush=True)
    try:
        emulator.run()
    except KeyboardInterrupt:
        pass
    finally:
        summary = emulator.summary()
        emulator.save(summary)
        emulator.sock.close()
        print('iso_rig_emulator: done: ' + ', '.join(f'{k} {v}' for k, v in
                                                     emulator.done_counts(summary).items()),
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
