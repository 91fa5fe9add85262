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
  * realtime: a timer at the sample rate; the newest command that arrived by tick n+1 is
    held (zero-order hold) over [n+1, n+2), so a command answering n in time adds one
    sample of delay (loop_delay_samples = 1). Commands for n that are not in by tick n+1
    count as missing; ticks the loop could not keep count as overruns.

--log FILE.npz writes every sample (see _Log) so the physics can be compared with the
offline core loop.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import sys
import time

import numpy as np

from iso_controller.core.excitation import AXES, KINDS, AxisExcitation, BaseExcitation
from iso_controller.core.rig import RigError, default_rig, load_rig
from iso_controller.core.simulated_rig import SimulatedRig
from iso_controller.topics import sample_stamp_ns
from iso_daq_bridge import protocol
from iso_daq_bridge.calibration import CalibrationError, load_calibration

LOOPBACK = '127.0.0.1'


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
    args = p.parse_args(argv)
    if not (args.rate_hz > 0 and np.isfinite(args.rate_hz)):
        p.error('--rate-hz must be positive')
    if args.noise_v < 0 or args.resend_timeout_s <= 0 or args.samples < 0:
        p.error('--noise-v >= 0, --resend-timeout-s > 0, --samples >= 0')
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
    """Per-sample record. Arrays, one row per sample n:
    sequence; base_accel_input a[n] (6); base_accel (6, the reading); payload_accel (6);
    sensor_force f_s[n] (6, N); raw (channels, V, as sent); applied_v (6, V over [n, n+1));
    applied_force (6, N over [n, n+1)); answered (bool: a command answering n was applied
    over [n, n+1) in lockstep, or arrived by tick n+1 in realtime); flags (of that command)."""

    FIELDS = ('sequence', 'base_accel_input', 'base_accel', 'payload_accel', 'sensor_force',
              'raw', 'applied_v', 'applied_force', 'answered', 'flags')

    def __init__(self):
        self.rows = {f: [] for f in self.FIELDS}

    def add(self, **values):
        for k, v in values.items():
            self.rows[k].append(np.array(v, copy=True))

    def save(self, path, **meta):
        count = min(len(v) for v in self.rows.values())
        arrays = {k: np.array(v[:count]) for k, v in self.rows.items()}
        np.savez(path, **arrays, **{k: np.asarray(v) for k, v in meta.items()})


class Emulator:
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
        self.bridge = (LOOPBACK, args.bridge_port)
        self.log = _Log()
        self.stats = {'samples': 0, 'resent': 0, 'commands': 0, 'rejected': 0,
                      'stale': 0, 'missing': 0, 'late': 0, 'overruns': 0}
        self.channels = self.calibration.output_count

    def sense(self):
        """Raw volts of the current sample and what they encode (the rig's reading)."""
        reading = self.rig.reading()
        raw = self.calibration.to_raw(reading.leg_force, reading.base_accel,
                                      reading.payload_accel)
        if self.args.noise_v > 0:
            raw = raw + self.rng.normal(0.0, self.args.noise_v, raw.size)
        return (raw, reading.leg_force, reading.base_accel, reading.payload_accel,
                self.rig.base_accel_input.copy())

    def send(self, n, raw, lockstep):
        data = protocol.encode_sensor(n, sample_stamp_ns(n, self.args.rate_hz), raw,
                                      self.session,
                                      protocol.FLAG_LOCKSTEP if lockstep else 0)
        try:
            self.sock.sendto(data, self.bridge)
        except OSError:
            pass      # nobody listening yet (ICMP): the resend or the next tick goes again

    def receive(self, timeout):
        """Command frames that arrived within timeout (s), decoded; bad ones counted."""
        got = []
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not ready:
            return got
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            except OSError:
                continue
            try:
                frame = protocol.decode_command(data, self.channels)
            except protocol.ProtocolError:
                self.stats['rejected'] += 1
                continue
            if frame.session != self.session:
                self.stats['stale'] += 1
                continue
            self.stats['commands'] += 1
            got.append(frame)
        return got

    def record(self, n, a_n, base, payload, f_s, raw, volts, applied, answered, flags):
        self.log.add(sequence=n, base_accel_input=a_n, base_accel=base,
                     payload_accel=payload, sensor_force=f_s, raw=raw.astype(np.float32),
                     applied_v=volts, applied_force=applied, answered=answered, flags=flags)
        self.stats['samples'] = n + 1

    def run_lockstep(self):
        total = self.args.samples or None
        n = 0
        while total is None or n < total:
            raw, f_s, base, payload, a_n = self.sense()
            self.send(n, raw, True)
            sent = time.monotonic()
            answer = None
            while answer is None:
                for frame in self.receive(self.args.resend_timeout_s):
                    if frame.answered_sequence == n:
                        answer = frame
                    else:
                        self.stats['stale'] += 1
                if answer is None and time.monotonic() - sent >= self.args.resend_timeout_s:
                    self.send(n, raw, True)
                    self.stats['resent'] += 1
                    sent = time.monotonic()
            volts = answer.values.astype(np.float32).astype(float)
            applied = self.calibration.volts_to_newtons(volts)
            self.record(n, a_n, base, payload, f_s, raw, volts, applied, True, answer.flags)
            self.rig.apply(applied)
            n += 1

    def run_realtime(self):
        total = self.args.samples or None
        period = 1.0 / self.args.rate_hz
        volts = np.zeros(self.channels)
        flags = 0
        newest = -1           # newest sequence answered
        start = time.monotonic()
        n = 0
        while total is None or n < total:
            raw, f_s, base, payload, a_n = self.sense()
            self.send(n, raw, False)
            deadline = start + (n + 1) * period
            answered = False
            while True:
                remaining = deadline - time.monotonic()
                for frame in self.receive(max(0.0, remaining)):
                    k = frame.answered_sequence
                    if k <= newest:
                        self.stats['stale'] += 1
                        continue
                    if k < n:
                        self.stats['late'] += 1
                    newest = k
                    volts, flags = frame.values.astype(float), frame.flags
                    answered = answered or k == n
                if remaining <= 0:
                    break
            if not answered:
                self.stats['missing'] += 1
            if time.monotonic() - deadline > period:
                self.stats['overruns'] += 1
            # The newest command is held over [n+1, n+2); record what held over [n, n+1).
            self.record(n, a_n, base, payload, f_s, raw, self._held_v, self._held_f,
                        answered, flags)
            self.rig.apply(self._held_f)
            self._held_v = volts.copy()
            self._held_f = self.calibration.volts_to_newtons(volts)
            n += 1

    def run(self):
        self._held_v, self._held_f = np.zeros(self.channels), np.zeros(6)
        if self.args.mode == 'lockstep':
            self.run_lockstep()
        else:
            self.run_realtime()

    def save(self):
        if self.args.log:
            self.log.save(self.args.log, sample_rate_hz=self.args.rate_hz,
                          mode=self.args.mode, session=self.session,
                          channel_names=np.array(self.calibration.names),
                          **{'stat_' + k: v for k, v in self.stats.items()})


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
        emulator.save()
        emulator.sock.close()
        print('iso_rig_emulator: done: ' + ', '.join(f'{k} {v}' for k, v in
                                                     emulator.stats.items()), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
