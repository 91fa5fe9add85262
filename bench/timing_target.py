"""A light timing target for the loop benchmarks: protocol version 1 frames of constant volts
on an absolute schedule, answers timed by their first arrival. No plant, no ROS, nothing of
iso_daq_bridge: written from docs/udp_protocol.md, so it measures the loop, not a target.

    python bench/timing_target.py --port P --rate-hz 10000 --seconds 20 --json FILE
        [--warmup-s 1] [--stop-pid PID --stop-at-s 10 --stop-ms 100]

Per tick n it sends the frame of sequence n at start + n / rate (sleeping in select() until
SPIN_S before the tick, then spinning), and reads every answer waiting. Figures, over the
ticks after --warmup-s (start-up and the bridge's bias window):
  within_period   answers to n that arrived before tick n + 1 and command (no SAFE,
                  WATCHDOG or BIAS flag), over the ticks
  answered        ticks with any answer at all, on time or not
  watchdog        ticks whose first answer carried WATCHDOG
  p50_us, p99_us  round trip: send of n to the first answer of n
  schedule_p50_us, schedule_p99_us  the target's own send lateness against its ticks
It asks the scheduler for a 100 us slice (--slice-us): on this kernel a process that is
woken while another computes otherwise waits out the other's slice, ~1.4 ms at p99.
With --stop-pid, the process group of PID is stopped (SIGSTOP) at --stop-at-s for --stop-ms
and continued (SIGCONT); recovery_samples: ticks from the one after SIGCONT to the first
whose answer arrived within the period again; within_before_stop, within_after_stop: the
steady state before the stop and from 1000 ticks after SIGCONT on, apart (a loop that comes
back but stays behind shows there).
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

HEADER = struct.Struct('<4sHHIHHQQ')      # magic, version, flags, session, count, 0, seq, t/n
SAFE, WATCHDOG, BIAS = 0x0001, 0x0002, 0x0004
SESSION = 11
INPUTS, OUTPUTS = 18, 6
SPIN_S = 60e-6                            # spin this long before each tick: select() wakes late


def frame(sequence: int, rate_hz: float, payload: bytes) -> bytes:
    return HEADER.pack(b'ISOS', 1, 0, SESSION, INPUTS, 0, sequence,
                       round(sequence * 1e9 / rate_hz)) + payload


def percentile_us(values_ns, q):
    return float(np.percentile(values_ns, q) / 1e3) if len(values_ns) else None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--port', type=int, required=True, help="the loop's UDP port on 127.0.0.1")
    p.add_argument('--rate-hz', type=float, required=True)
    p.add_argument('--seconds', type=float, default=10.0)
    p.add_argument('--warmup-s', type=float, default=1.0)
    p.add_argument('--json', help='write the figures here (else print them)')
    p.add_argument('--stop-pid', type=int, help='SIGSTOP the process group of this pid once')
    p.add_argument('--stop-at-s', type=float, default=10.0)
    p.add_argument('--stop-ms', type=float, default=100.0)
    p.add_argument('--slice-us', type=float, default=100.0,
                   help="this process's scheduler slice (Linux 6.12 on; 0: the default): a "
                        'hardware target keeps its clock whatever the PC does, so this one '
                        'asks to take the CPU back the moment its tick is due')
    args = p.parse_args(argv)
    if args.slice_us:
        from iso_controller.core.realtime import request_slice
        error = request_slice(args.slice_us * 1e-6)
        if error:
            print(f'timing_target: slice refused ({os.strerror(error)})', file=sys.stderr)
    rate = args.rate_hz
    count = int(round(args.seconds * rate))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.setblocking(False)
    address = ('127.0.0.1', args.port)
    payload = struct.pack(f'<{INPUTS}f', *([0.05] * 6 + [0.0] * (INPUTS - 6)))
    sent_ns = np.zeros(count, dtype=np.int64)
    first_ns = np.full(count, -1, dtype=np.int64)
    first_flags = np.zeros(count, dtype=np.uint16)
    period_ns = 1e9 / rate
    stop_tick = int(args.stop_at_s * rate) if args.stop_pid else -1
    cont_tick = -1

    def read_answers():
        while True:
            try:
                data = sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:                      # ICMP: nobody on the port yet
                continue
            now = time.perf_counter_ns()
            if len(data) < HEADER.size:
                continue
            magic, _v, flags, session, _m, _r, answered, _c = HEADER.unpack_from(data)
            if magic == b'ISOC' and session == SESSION and 0 <= answered < count \
                    and first_ns[answered] < 0:
                first_ns[answered], first_flags[answered] = now, flags

    start = time.perf_counter_ns() + 50_000_000
    for n in range(count):
        due = start + round(n * period_ns)
        while True:
            wait = (due - time.perf_counter_ns()) / 1e9 - SPIN_S
            if wait <= 0:
                break
            if select.select([sock], [], [], wait)[0]:
                read_answers()
        while time.perf_counter_ns() < due:
            pass
        sent_ns[n] = time.perf_counter_ns()
        sock.sendto(frame(n, rate, payload), address)
        read_answers()
        if n == stop_tick:
            os.killpg(os.getpgid(args.stop_pid), signal.SIGSTOP)
            resume_at = time.perf_counter_ns() + int(args.stop_ms * 1e6)
            # keep the schedule meanwhile: the frames pile up in the loop's socket
            while time.perf_counter_ns() < resume_at:
                pass
            os.killpg(os.getpgid(args.stop_pid), signal.SIGCONT)
            cont_tick = n + 1 + int(args.stop_ms * 1e-3 * rate)
    end = time.perf_counter_ns() + int(0.05e9)
    while time.perf_counter_ns() < end:
        read_answers()
        time.sleep(0.001)
    sock.close()

    due = start + np.rint(np.arange(count) * period_ns).astype(np.int64)
    skip = int(args.warmup_s * rate)
    arrived = first_ns >= 0
    next_tick = due + int(round(period_ns))
    commanding = (first_flags & (SAFE | WATCHDOG | BIAS)) == 0
    within = arrived & (first_ns < next_tick) & commanding
    keep = np.arange(count) >= skip
    if stop_tick >= 0:       # the stop itself and its recovery are not the steady state
        keep &= (np.arange(count) < stop_tick) | (np.arange(count) >= cont_tick + 1000)
    ticks = int(keep.sum())
    round_trip = (first_ns - sent_ns)[keep & arrived]
    lateness = (sent_ns - due)[keep]
    out = {'rate_hz': rate, 'ticks': ticks,
           'within_period': float(within[keep].sum() / max(ticks, 1)),
           'answered': float(arrived[keep].sum() / max(ticks, 1)),
           'missed': int(ticks - within[keep].sum()),
           'watchdog': int(np.count_nonzero(keep & arrived & (first_flags & WATCHDOG > 0))),
           'p50_us': percentile_us(round_trip, 50), 'p99_us': percentile_us(round_trip, 99),
           'schedule_p50_us': percentile_us(lateness, 50),
           'schedule_p99_us': percentile_us(lateness, 99)}
    if cont_tick >= 0:
        again = np.flatnonzero(within[cont_tick:])
        out['recovery_samples'] = int(again[0]) if again.size else None
        # steady state before the stop and after its recovery, apart: a loop that comes
        # back but stays behind shows here, not in recovery_samples
        before = keep & (np.arange(count) < stop_tick)
        after = keep & (np.arange(count) >= cont_tick + 1000)
        out['within_before_stop'] = float(within[before].sum() / max(before.sum(), 1))
        out['within_after_stop'] = float(within[after].sum() / max(after.sum(), 1))
    text = json.dumps(out, indent=1)
    if args.json:
        with open(args.json, 'w') as stream:
            stream.write(text)
    else:
        print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
