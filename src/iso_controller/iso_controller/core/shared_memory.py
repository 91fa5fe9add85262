"""Memory shared by the loop process and its ROS host (core/loop_process.py). No ROS.

A SharedBlock is an anonymous in-memory file (Linux memfd) mapped into both processes; the
loop process inherits it as a file descriptor. Nothing has a name, so a process that is
killed leaves nothing behind to unlink (multiprocessing.shared_memory's named segments
need a resource tracker for that, one more process per loop).

Two structures live in blocks:
  * the loop's record ring (core/loop.py's SampleRecords, built on a block's arrays): one
    writer, one reader, the write count in the block itself;
  * a SeqlockRecord: a small record of numbers and texts that one process rewrites whole
    and the other reads whole, never half-written (a sequence lock: no lock to wait on, so
    the loop never waits for the host).

Ordering. The writer stores the rows, then the count (or the fields, then the sequence);
the reader loads the count, then the rows. x86-64 keeps stores in order and loads in order
(TSO), which is what both rely on. Weakly ordered CPUs (ARM) would need barriers that
Python cannot express; the suite runs its loop process on x86-64 rig PCs.
"""

from __future__ import annotations

import mmap
import os
import time

import numpy as np

__all__ = ['BlockLayout', 'SeqlockRecord', 'SharedBlock']

_ALIGN = 64                          # a cache line: no two arrays share one


class BlockLayout:
    """Named arrays placed one after another, each on its own cache line."""

    def __init__(self):
        self.fields: dict[str, tuple[int, tuple, np.dtype]] = {}
        self.size = 0

    def add(self, name: str, shape, dtype) -> None:
        shape = (int(shape),) if np.isscalar(shape) else tuple(int(n) for n in shape)
        dtype = np.dtype(dtype)
        self.fields[name] = (self.size, shape, dtype)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        self.size += -(-max(nbytes, 1) // _ALIGN) * _ALIGN

    def arrays(self, block: 'SharedBlock', base: int = 0) -> dict[str, np.ndarray]:
        """The fields as arrays over `block`, from byte `base` on."""
        return {name: block.array(base + offset, shape, dtype)
                for name, (offset, shape, dtype) in self.fields.items()}


class SharedBlock:
    """`size` bytes of memory to share with a child process (fd: attach to an inherited
    one instead of creating it)."""

    def __init__(self, size: int, fd: int | None = None, name: str = 'iso loop'):
        self.size = int(size)
        self.owner = fd is None
        if fd is None:
            fd = os.memfd_create(name, os.MFD_CLOEXEC)
            os.ftruncate(fd, self.size)
        self.fd = fd
        self._map = mmap.mmap(fd, self.size)

    def fileno(self) -> int:
        return self.fd

    def array(self, offset: int, shape, dtype) -> np.ndarray:
        return np.ndarray(shape, dtype=dtype, buffer=self._map, offset=offset)

    def close(self) -> None:
        """Close the descriptor; the memory stays mapped while arrays over it live."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class SeqlockRecord:
    """Numbers and short texts that one process writes whole and another reads whole.

    numbers: field names (float64; integers up to 2**53 exactly); texts: field names
    (UTF-8, at most `text_bytes` bytes, longer ones cut). Build it with the same fields on
    both sides, over the same block and offset (layout() gives the bytes it needs).
    """

    def __init__(self, block: SharedBlock, numbers, texts=(), text_bytes: int = 480,
                 base: int = 0):
        self.names, self.texts = tuple(numbers), tuple(texts)
        arrays = self.layout(self.names, self.texts, text_bytes).arrays(block, base)
        self._sequence = arrays['sequence']
        self._numbers = arrays['numbers']
        self._text = arrays['text']
        self._length = arrays['length']
        self._index = {name: k for k, name in enumerate(self.names)}
        self._text_bytes = int(text_bytes)
        self._last = ({name: 0.0 for name in self.names}, {name: '' for name in self.texts})

    @staticmethod
    def layout(numbers, texts=(), text_bytes: int = 480) -> BlockLayout:
        layout = BlockLayout()
        layout.add('sequence', 1, np.int64)
        layout.add('numbers', max(1, len(numbers)), np.float64)
        layout.add('text', (max(1, len(texts)), int(text_bytes)), np.uint8)
        layout.add('length', max(1, len(texts)), np.int64)
        return layout

    def write(self, numbers: dict, texts: dict | None = None) -> None:
        """(The writer.) Replace the fields given; the others keep their values."""
        self.begin()
        self.set(numbers, texts)
        self.end()

    def begin(self) -> None:
        """(The writer.) Readers keep the last whole record from now until end()."""
        self._sequence[0] += 1                       # odd: being written

    def set(self, numbers: dict, texts: dict | None = None) -> None:
        """(The writer, between begin() and end().)"""
        for name, value in numbers.items():
            self._numbers[self._index[name]] = value
        for k, name in enumerate(self.texts):
            if texts and name in texts:
                data = str(texts[name]).encode()[:self._text_bytes]
                self._text[k, :len(data)] = np.frombuffer(data, np.uint8)
                self._length[k] = len(data)

    def end(self) -> None:
        self._sequence[0] += 1                       # even: whole

    def read(self, tries: int = 100) -> tuple[dict, dict]:
        """(The reader.) (numbers, texts) as one write left them: the newest whole one,
        or, while the writer is stopped half-way (descheduled on a busy machine), the last
        whole one this reader saw (all zeros and empty before any)."""
        for _ in range(tries):
            before = int(self._sequence[0])
            if before % 2:
                time.sleep(0)                        # let the writer finish
                continue
            numbers = self._numbers.copy()
            lengths = self._length.copy()
            text = self._text.copy()
            if int(self._sequence[0]) == before:
                self._last = (
                    {name: float(numbers[k]) for k, name in enumerate(self.names)},
                    {name: bytes(text[k, :int(lengths[k])]).decode(errors='replace')
                     for k, name in enumerate(self.texts)})
                break
        return self._last
