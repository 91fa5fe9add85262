"""Opt-in real-time settings for the thread that runs the loop. Plain Python, no ROS.

Each one is asked of the operating system from the loop's own thread (priority and CPU
affinity are per thread on Linux) and reported as one line; a refusal (no CAP_SYS_NICE, no
memlock limit, a CPU that does not exist) is a line saying so, never a failure: the loop
runs without it.

  realtime_priority   SCHED_FIFO at 1..99 for the loop thread (0: normal scheduling)
  cpu_affinity        CPUs the loop thread may run on, e.g. [1] (empty: any)
  lock_memory         mlockall(MCL_CURRENT | MCL_FUTURE): no page faults on the loop's path
  gc_freeze           gc.freeze() then gc.disable(): no collector pause in the loop (the
                      loop allocates no reference cycles; the rest of the process's
                      cycles are collected when the loop stops)
  switch_interval_s   sys.setswitchinterval: how long another Python thread may hold the
                      GIL before the loop gets it back (default 5 ms; the loop wants ~0.1 ms)
  slice_s             the loop thread's time slice under Linux's EEVDF scheduler (6.12 on:
                      sched_setattr's sched_runtime, no privilege needed): a thread that asks
                      for a short slice gets an early deadline, so when it wakes it takes the
                      CPU from a busy one at once instead of after the busy one's slice
                      (~3 ms). Nice and SCHED_IDLE do not buy that: measured, a minimal loop
                      beside a process that computes for 1.5 ms every 10 ms answered 85 % of
                      its samples in time with that process at nice 19, 98 % with a 100 us
                      slice for the loop and its target (docs/performance.md)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import errno
import gc
import os
import platform
import struct
import sys

__all__ = ['RealtimeOptions', 'apply_realtime_options', 'release_realtime_options']

_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: sched_setattr's system call number by machine (glibc has no wrapper).
_SYS_SCHED_SETATTR = {'x86_64': 314, 'aarch64': 274}
#: struct sched_attr up to sched_period (the kernel's SCHED_ATTR_SIZE_VER0, 48 bytes).
_SCHED_ATTR = struct.Struct('=IIQiIQQQ')
#: The slices the kernel accepts, s (sched_runtime for SCHED_OTHER: 0.1 to 100 ms).
SLICE_RANGE_S = (1e-4, 0.1)


@dataclasses.dataclass(frozen=True)
class RealtimeOptions:
    realtime_priority: int = 0
    cpu_affinity: tuple = ()
    lock_memory: bool = False
    gc_freeze: bool = False
    switch_interval_s: float = 0.0       # 0: leave the interpreter's default
    slice_s: float = 0.0                 # 0: leave the scheduler's default slice

    def check(self) -> None:
        if not 0 <= int(self.realtime_priority) <= 99:
            raise ValueError(f'realtime_priority must be 0 (off) or 1..99, got '
                             f'{self.realtime_priority}')
        if any(int(c) < 0 for c in self.cpu_affinity):
            raise ValueError(f'cpu_affinity must list CPU numbers >= 0, got '
                             f'{list(self.cpu_affinity)}')
        if not 0 <= self.switch_interval_s <= 1.0:
            raise ValueError(f'switch_interval_s must be in [0, 1] s (0: default), got '
                             f'{self.switch_interval_s}')
        low, high = SLICE_RANGE_S
        if self.slice_s != 0 and not low <= self.slice_s <= high:
            raise ValueError(f'slice_s must be 0 (default) or in [{low:g}, {high:g}] s, got '
                             f'{self.slice_s}')


def apply_realtime_options(options: RealtimeOptions) -> list[str]:
    """Apply each option from the calling thread; one line per option asked for."""
    lines = []
    if options.switch_interval_s > 0:
        sys.setswitchinterval(float(options.switch_interval_s))
        lines.append(f'GIL switch interval {sys.getswitchinterval() * 1e6:.0f} us')
    if options.cpu_affinity:
        cpus = sorted({int(c) for c in options.cpu_affinity})
        try:
            os.sched_setaffinity(0, cpus)          # 0: the calling thread, on Linux
            lines.append(f'loop thread on CPU {cpus}')
        except (OSError, ValueError) as error:
            lines.append(f'cpu_affinity {cpus} refused by the OS ({error}); running on any '
                         'CPU')
    if options.slice_s:
        lines.append(_ask_slice(options.slice_s))
    if options.realtime_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(options.realtime_priority)))
            lines.append(f'loop thread SCHED_FIFO priority {options.realtime_priority}')
        except (OSError, AttributeError) as error:
            lines.append(f'realtime_priority {options.realtime_priority} refused by the OS '
                         f'({error}; needs CAP_SYS_NICE or an rtprio limit); normal '
                         'scheduling')
    if options.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            lines.append('memory locked (mlockall)')
        else:
            errno = ctypes.get_errno()
            lines.append(f'lock_memory refused by the OS ({os.strerror(errno)}; needs '
                         'CAP_IPC_LOCK or a memlock limit); memory may page')
    if options.gc_freeze:
        gc.collect()
        gc.freeze()
        gc.disable()
        lines.append('garbage collector frozen and disabled while the loop runs')
    return lines


def request_slice(slice_s: float) -> int:
    """Ask the scheduler for a time slice of slice_s for the calling thread (SCHED_OTHER,
    nice kept). Returns 0, or the errno of the refusal (ENOSYS: no such call here; EINVAL:
    a kernel before 6.12, or a slice out of SLICE_RANGE_S)."""
    number = _SYS_SCHED_SETATTR.get(platform.machine())
    if number is None or not sys.platform.startswith('linux'):
        return errno.ENOSYS
    attr = ctypes.create_string_buffer(_SCHED_ATTR.pack(
        _SCHED_ATTR.size, os.SCHED_OTHER, 0, os.getpriority(os.PRIO_PROCESS, 0), 0,
        round(slice_s * 1e9), 0, 0))
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(number, 0, attr, 0) == 0:                # 0: the calling thread
        return 0
    return ctypes.get_errno()


def _ask_slice(slice_s: float) -> str:
    error = request_slice(slice_s)
    if error == 0:
        return f'loop thread asks for a {slice_s * 1e6:.0f} us scheduler slice'
    return (f'slice_s {slice_s * 1e6:.0f} us refused by the OS ({os.strerror(error)}; needs '
            "Linux 6.12's EEVDF slices); the default slice")


def release_realtime_options(options: RealtimeOptions) -> None:
    """Undo what must not outlive the loop (the disabled collector)."""
    if options.gc_freeze:
        gc.unfreeze()
        gc.enable()
