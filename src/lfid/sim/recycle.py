"""Memory for the simulator pool's large replies, recycled once a consumer
has let go of every array that views it.

Why: on the development machine (a VM) a page of fresh memory costs about
12 us to fault in. Copying a chunk of rollouts (24 x 17 frames x 64 KiB,
~26 MB) out of a worker's bulk area into new arrays ran at 0.35 GB/s, against
10.9 GB/s into pages already mapped (``benchmarks/bench_simulator.py`` prints
both), so at 256 px the pool's main process, not its workers, set the pace.
glibc returns such large blocks to the kernel on free, so a plain loop over
calls gets fresh pages every time.

Two kinds of memory, one rule: a reply array is a view of a buffer whose
base is not an ndarray (an anonymous mmap, or a memoryview of the bulk
area), so numpy's view chains stop at it: every slice, split or reshape of
it keeps it alive, and its finalizer runs only when the last of them is
gone. ``SharedReplies`` hands out regions of a worker's bulk area, which the
reply arrays view in place; ``ReplyBuffers`` holds the copies made when the
area runs short, and reuses their pages. Nothing is reused under a live array.
"""

from __future__ import annotations

import collections
import mmap
import threading
import weakref

import numpy as np

MIN_BYTES = 1 << 20  # smaller arrays come from malloc, whose small blocks it recycles itself
_GRAIN = 1 << 20

# Finalizers only append what they give back to a deque (thread-safe, no lock):
# one can run inside a locked section of the same thread (the cyclic garbage
# collector runs on any allocation), where taking the lock would deadlock.
# Each locked section first takes in what the deque holds.


class ReplyBuffers:
    """Recycled uint8 buffers for reply arrays of at least MIN_BYTES.

    Args:
        keep_bytes: the most spare (unused) buffer bytes kept for reuse.
    """

    def __init__(self, keep_bytes: int = 512 << 20):
        self.keep_bytes = int(keep_bytes)
        self._spares: list[mmap.mmap] = []
        self._returned: collections.deque = collections.deque()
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
        weakref.finalize(array, self._returned.append, buffer)
        return array

    def spare_bytes(self) -> int:
        with self._lock:
            self._take_in_returned()
            return sum(len(b) for b in self._spares)

    def clear(self) -> None:
        with self._lock:
            self._take_in_returned()
            self._spares.clear()

    def _take(self, nbytes: int) -> mmap.mmap:
        with self._lock:
            self._take_in_returned()
            # The smallest spare that fits and wastes at most half of itself.
            fits = [k for k, b in enumerate(self._spares) if nbytes <= len(b) <= 2 * nbytes]
            if fits:
                self.reused += 1
                return self._spares.pop(min(fits, key=lambda k: len(self._spares[k])))
        return mmap.mmap(-1, -(-nbytes // _GRAIN) * _GRAIN)

    def _take_in_returned(self) -> None:
        while self._returned:
            self._spares.append(self._returned.popleft())
        while sum(len(b) for b in self._spares) > self.keep_bytes:
            self._spares.pop(0)  # the oldest spare goes back to the kernel


class SharedReplies:
    """The pool's side of one worker's bulk area: regions handed to requests,
    and reply arrays that view them in place.

    Why: at 256 px, copying each reply out of the area (~1 MB a rollout) took
    about a fifth of a core in the pool's process, the core two workers
    needed. Here a request reserves a region as large as its reply can be;
    the reply's arrays are views of it, and the region goes back to the free
    list when the last of them is collected (the same rule as ReplyBuffers).
    While less than ``keep_free`` bytes would stay free (a consumer holding
    many replies), a reply is copied into ``buffers`` instead and its region
    freed at once, so requests always find room.

    Args:
        bulk: the worker's BulkArea, as this process maps it.
        buffers: where replies are copied when the area runs short.
        keep_free: bytes kept free for the requests that follow.
    """

    def __init__(self, bulk, buffers: ReplyBuffers, keep_free: int):
        self.bulk = bulk
        self.buffers = buffers
        self.keep_free = int(keep_free)
        self._free = [(0, len(bulk.bytes))]  # (offset, length), sorted, coalesced
        self._returned: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self.copied = 0  # replies copied out because the area ran short (tests read it)

    def free_bytes(self) -> int:
        with self._lock:
            self._take_in_returned()
            return sum(length for _, length in self._free)

    def reserve(self, nbytes: int):
        """A free region [offset, length] of at least ``nbytes`` (rounded up
        to 64), or None where none is large enough."""
        nbytes = -(-int(nbytes) // 64) * 64
        with self._lock:
            self._take_in_returned()
            for k, (offset, length) in enumerate(self._free):
                if length >= nbytes:
                    self._free[k] = (offset + nbytes, length - nbytes)
                    if self._free[k][1] == 0:
                        del self._free[k]
                    return [offset, nbytes]
        return None

    def release(self, offset: int, length: int) -> None:
        """Give a region back (safe from a finalizer, see the note above)."""
        if length > 0:
            self._returned.append((offset, length))

    def _take_in_returned(self) -> None:
        if self._returned:
            while self._returned:
                self._free.append(self._returned.popleft())
            self._free.sort()
            merged = [self._free[0]]
            for start, size in self._free[1:]:
                last_start, last_size = merged[-1]
                if last_start + last_size == start:
                    merged[-1] = (last_start, last_size + size)
                else:
                    merged.append((start, size))
            self._free = merged

    def settle(self, region, arrays: dict) -> dict:
        """The reply arrays of a request that had ``region``: those in it
        become views of one buffer that frees the used part when collected
        (or copies, where the area runs short); the unused tail is freed now."""
        start, length = region
        offsets = {name: self.bulk.offset_of(array, start, start + length)
                   for name, array in arrays.items()}
        inside = {name: offset for name, offset in offsets.items() if offset is not None}
        used = max((inside[name] + arrays[name].nbytes for name in inside), default=start) - start
        used = -(-used // 64) * 64
        self.release(start + used, length - used)
        if not inside:
            return arrays
        if self.free_bytes() < self.keep_free:
            self.copied += 1
            for name in inside:
                copy = self.buffers.empty(arrays[name].shape, arrays[name].dtype)
                np.copyto(copy, arrays[name])
                arrays[name] = copy
            self.release(start, used)
            return arrays
        # Its base is a memoryview, not an ndarray, so views of it stop at it.
        owner = np.frombuffer(memoryview(self.bulk.bytes)[start:start + used], np.uint8)
        weakref.finalize(owner, self.release, start, used)
        for name, offset in inside.items():
            array = arrays[name]
            arrays[name] = owner[offset - start:offset - start + array.nbytes].view(
                array.dtype).reshape(array.shape)
        return arrays
