"""Memory for the simulator pool's large replies, recycled once a consumer
has let go of every array that views it.

Why: on the development machine (a VM) a page of fresh memory costs about
12 us to fault in. Copying a chunk of rollouts (24 x 17 frames x 64 KiB,
~26 MB) out of a worker's bulk area into new arrays ran at 0.35 GB/s, against
10.9 GB/s into pages already mapped (``benchmarks/bench_simulator.py`` prints
both), so at 256 px the pool's main process, not its workers, set the pace.
glibc returns such large blocks to the kernel on free, so a plain loop over
calls gets fresh pages every time.

Here each reply array is a view of a buffer this object hands out. The
array given to the caller is an ndarray over an anonymous mmap (its buffer), so
numpy's view chains stop at it: every slice, split or reshape of it keeps it
alive, and its finalizer runs only when the last of them is gone. Then the
buffer goes back to the spare list (up to ``keep_bytes`` of spares), and the
next reply reuses its pages. A consumer that holds its results keeps its
buffers; nothing is ever reused under a live array.
"""

from __future__ import annotations

import mmap
import threading
import weakref

import numpy as np

MIN_BYTES = 1 << 20  # smaller arrays come from malloc, whose small blocks it recycles itself
_GRAIN = 1 << 20


class ReplyBuffers:
    """Recycled uint8 buffers for reply arrays of at least MIN_BYTES.

    Args:
        keep_bytes: the most spare (unused) buffer bytes kept for reuse.
    """

    def __init__(self, keep_bytes: int = 512 << 20):
        self.keep_bytes = int(keep_bytes)
        self._spares: list[mmap.mmap] = []
        self._lock = threading.Lock()
        self.reused = 0  # buffers handed out again (tests read it)

    def empty(self, shape: tuple, dtype) -> np.ndarray:
        """A writable, uninitialised array of ``shape`` and ``dtype``."""
        dtype = np.dtype(dtype)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if nbytes < MIN_BYTES:
            return np.empty(shape, dtype)
        buffer = self._take(nbytes)
        # Its base is the mmap, not an ndarray, so views of it stop at it.
        array = np.ndarray(shape, dtype, buffer=buffer)
        weakref.finalize(array, self._give_back, buffer)
        return array

    def spare_bytes(self) -> int:
        with self._lock:
            return sum(len(b) for b in self._spares)

    def clear(self) -> None:
        with self._lock:
            self._spares.clear()

    def _take(self, nbytes: int) -> mmap.mmap:
        with self._lock:
            # The smallest spare that fits and wastes at most half of itself.
            fits = [k for k, b in enumerate(self._spares) if nbytes <= len(b) <= 2 * nbytes]
            if fits:
                self.reused += 1
                return self._spares.pop(min(fits, key=lambda k: len(self._spares[k])))
        return mmap.mmap(-1, -(-nbytes // _GRAIN) * _GRAIN)

    def _give_back(self, buffer: mmap.mmap) -> None:
        with self._lock:
            self._spares.append(buffer)
            while sum(len(b) for b in self._spares) > self.keep_bytes:
                self._spares.pop(0)  # the oldest spare goes back to the kernel
