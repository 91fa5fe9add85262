#!/usr/bin/env python3
"""Run a command beside N CPU hogs (busy-looping processes at normal priority) that this
script starts and stops itself, and say how long the command took.

    python3 tools/with_cpu_hogs.py [--hogs 2] -- COMMAND [ARGS...]

The bar the suite and the demo are held to: they pass on a machine that is doing other work
(`make test-loaded`). Exits with the command's exit code.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

HOG = 'while True: pass'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--hogs', type=int, default=2, help='busy-looping processes (2)')
    parser.add_argument('command', nargs=argparse.REMAINDER, help='-- command [args...]')
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ['--'] else args.command
    if not command or args.hogs < 0:
        parser.error('give --hogs >= 0 and a command after --')
    # Started in the background of a script, this process and its command would ignore
    # SIGINT: the suite stops its nodes with SIGINT, and Ctrl-C / kill -INT must stop this.
    # A handled signal is reset to the default in a child at exec, an ignored one is not.
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    hogs = [subprocess.Popen([sys.executable, '-c', HOG]) for _ in range(args.hogs)]
    print(f'with_cpu_hogs: {args.hogs} CPU hogs running (pids '
          f'{" ".join(str(h.pid) for h in hogs)}) on {os.cpu_count()} cores: '
          f'{" ".join(command)}', flush=True)
    start = time.monotonic()
    try:
        code = subprocess.call(command)
    except KeyboardInterrupt:
        code = 130
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    elapsed = time.monotonic() - start
    print(f'with_cpu_hogs: {" ".join(command)} exited {code} after {elapsed:.0f} s '
          f'({elapsed / 60:.1f} min) beside {args.hogs} CPU hogs', flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
