"""The minimal one-process loop the rig loop is measured against: UDP in, a 30-state law
step, UDP out. No ROS, no bridge, no records: this machine's limit for a Python loop.

    python bench/reference_loop.py [--port 0] [--busy-poll-s 0.0001]

Prints "reference_loop ready on port P", then answers every protocol version 1 sensor frame
(docs/udp_protocol.md) with a command of its sequence: the newest of those waiting, like the
rig loop (older ones are dropped). The law step is x = A x + B u, f = C x + D u with a
stable random A (30 states), u the six first channels: the size of the paper's law.
--slice-us asks for a scheduler slice as iso_rig's loop.slice_s does (off by default, as
there).
Stops on SIGINT or SIGTERM.
"""
from __future__ import annotations

import argparse
import select
import signal
import socket
import struct
import sys
import time

import numpy as np

HEADER = struct.Struct('<4sHHIHHQQ')
OUTPUTS = 6


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--port', type=int, default=0)
    p.add_argument('--busy-poll-s', type=float, default=1e-4,
                   help='spin on the socket this long before sleeping in select(), s')
    p.add_argument('--extra-us', type=float, default=0.0,
                   help='spin this long more per answered frame, before the answer leaves: '
                        'what a loop that much costlier would reach here')
    p.add_argument('--slice-us', type=float, default=0.0,
                   help="the scheduler slice it asks for, as iso_rig's loop.slice_s (0: the "
                        "kernel's)")
    args = p.parse_args(argv)
    if args.slice_us:
        from iso_controller.core.realtime import request_slice
        request_slice(args.slice_us * 1e-6)
    extra_s = args.extra_us * 1e-6
    rng = np.random.default_rng(0)
    n = 30
    a = rng.normal(size=(n, n))
    a *= 0.9 / np.max(np.abs(np.linalg.eigvals(a)))
    step = np.block([[a, rng.normal(size=(n, 6))], [rng.normal(size=(6, n)),
                                                     rng.normal(size=(6, 6))]]) * 1e-3
    x = np.zeros(n)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.bind(('127.0.0.1', args.port))
    sock.setblocking(False)
    print(f'reference_loop ready on port {sock.getsockname()[1]}', flush=True)
    running = [True]

    def stop(*_):
        running[0] = False
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    counter = 0
    while running[0]:
        newest = None
        spin_end = time.perf_counter() + args.busy_poll_s
        while newest is None:
            try:
                while True:                   # drain: answer only the newest
                    newest = sock.recvfrom(2048)
            except BlockingIOError:
                pass
            if newest is not None or not running[0]:
                break
            if time.perf_counter() >= spin_end:
                select.select([sock], [], [], 0.05)
                spin_end = time.perf_counter() + args.busy_poll_s
        if newest is None:
            continue
        data, address = newest
        if len(data) < HEADER.size:
            continue
        magic, version, _f, session, count, _r, sequence, _t = HEADER.unpack_from(data)
        if magic != b'ISOS':
            continue
        u = np.frombuffer(data, '<f4', 6, HEADER.size).astype(float)
        out = step @ np.concatenate([x, u])
        x = out[:n]
        counter += 1
        if extra_s:
            spin_from = time.perf_counter()
            while time.perf_counter() - spin_from < extra_s:
                pass
        sock.sendto(HEADER.pack(b'ISOC', 1, 0, session, OUTPUTS, 0, sequence, counter)
                    + struct.pack('<6f', *out[n:]), address)
    sock.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
