"""A simulator that remembers the scoring inputs it made.

The seeds of a cell score the same test candidates, and so do cells that
read the same inputs (first frames at one resolution, or rollouts of one
length): without a memory each of them renders or simulates every candidate
again. At the cpu scale a GD-8 evaluation rolls out 50,000 candidates, about
a minute of both cores a seed (docs/measurements.md). An experiment's
evaluations fetch through one ``RememberingSimulator``; everything else
(statuses, attempts, data builds, heat maps) goes to the pool as before.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import Optional, Sequence

import numpy as np

from lfid.sim.simulator import FirstFrames, Rollouts, Simulator

# What a laptop can spare beside training: a GD-8 evaluation's rollouts at
# 64 px (50 test tasks x 1,000 candidates, invalid ones frameless) take about
# 1 GiB, first frames at 64 px about 0.2 GiB.
DEFAULT_MAX_BYTES = 2 << 30


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only copy, out of the pool's shared memory, which it reuses."""
    copy = np.array(array, copy=True)
    copy.flags.writeable = False
    return copy


class RememberingSimulator:
    """``pool`` with ``first_frames`` and ``rollouts`` remembered: a call with
    the same tasks, actions and options as an earlier one returns that call's
    result (read-only arrays), the least recently used ones forgotten beyond
    ``max_bytes``. Every other method is the pool's.

    hits, misses: how many calls were answered from memory, and not.
    """

    def __init__(self, pool: Simulator, max_bytes: int = DEFAULT_MAX_BYTES):
        if not isinstance(max_bytes, int) or max_bytes < 0:
            raise ValueError(f"max_bytes must be a non-negative integer, got {max_bytes!r}")
        self._pool, self.max_bytes = pool, max_bytes
        self._kept: OrderedDict = OrderedDict()  # key -> (result, bytes)
        self._bytes = 0
        self.hits = self.misses = 0

    def __getattr__(self, name):
        return getattr(self._pool, name)

    @staticmethod
    def _key(method: str, task_ids: Sequence[str], actions, **options) -> str:
        digest = hashlib.sha256(method.encode())
        digest.update("\0".join(task_ids).encode())
        actions = np.ascontiguousarray(actions, np.float64)
        digest.update(repr(actions.shape).encode() + actions.tobytes())
        digest.update(repr(sorted(options.items())).encode())
        return digest.hexdigest()

    def _recall(self, key: str):
        if key in self._kept:
            self._kept.move_to_end(key)
            self.hits += 1
            return self._kept[key][0]
        self.misses += 1
        return None

    def _keep(self, key: str, made, size: int, frozen):
        """``frozen(made)`` kept under ``key``; ``made`` itself (not copied)
        where it alone is over the budget."""
        if size > self.max_bytes:
            return made
        result = frozen(made)
        self._kept[key] = (result, size)
        self._bytes += size
        while self._bytes > self.max_bytes:
            _, (_, dropped) = self._kept.popitem(last=False)
            self._bytes -= dropped
        return result

    def first_frames(self, task_ids: Sequence[str], actions,
                     resolution: Optional[int] = None) -> FirstFrames:
        key = self._key("first_frames", task_ids, actions, resolution=resolution)
        kept = self._recall(key)
        if kept is not None:
            return kept
        made = self._pool.first_frames(task_ids, actions, resolution=resolution)
        return self._keep(key, made, made.frames.nbytes + made.valid.nbytes,
                          lambda m: FirstFrames(_frozen(m.frames), _frozen(m.valid)))

    def rollouts(self, task_ids: Sequence[str], actions, stride: int = 60,
                 max_frames: Optional[int] = None, resolution: Optional[int] = None,
                 truncate: bool = False) -> Rollouts:
        key = self._key("rollouts", task_ids, actions, stride=stride, max_frames=max_frames,
                        resolution=resolution, truncate=truncate)
        kept = self._recall(key)
        if kept is not None:
            return kept
        made = self._pool.rollouts(task_ids, actions, stride=stride, max_frames=max_frames,
                                   resolution=resolution, truncate=truncate)
        size = made.statuses.nbytes + sum(np.asarray(f).nbytes for f in made.frames)
        return self._keep(key, made, size,
                          lambda m: Rollouts(_frozen(m.statuses), [_frozen(f) for f in m.frames]))
