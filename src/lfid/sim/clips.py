"""Ground-truth clips: rollouts at 1 s intervals, padded to a fixed length.

What the datasets store, the GD scorers read and exp5 degrades, so it lives
with the simulator rather than with any one of them. A solved run stops
early; its last frame is repeated, as the paper does.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from lfid.sim.simulator import Simulator


def pad_rollout(frames: np.ndarray, length: int) -> np.ndarray:
    """(T, H, W) -> (length, H, W): the first ``length`` frames, the last one
    repeated where the rollout is shorter (a solved run stops early)."""
    if len(frames) == 0:
        raise ValueError("a valid action has at least one frame")
    if len(frames) >= length:
        return frames[:length]
    return np.concatenate([frames, np.repeat(frames[-1:], length - len(frames), axis=0)])


def pad_rollouts(rollouts: list, length: int, size: int) -> np.ndarray:
    """N rollouts (T_i, R, R) -> uint8 (N, length, R, R), each padded by
    ``pad_rollout``; all zeros where a rollout is empty (an invalid action)."""
    empty = np.zeros((length, size, size), np.uint8)
    if not rollouts:
        return np.zeros((0, length, size, size), np.uint8)
    return np.stack([pad_rollout(f, length) if len(f) else empty for f in rollouts])


def rollout_clips(pool: Simulator, task_ids: Sequence[str], actions: np.ndarray,
                  num_frames: int, resolution: int, truncate: bool = False) -> tuple:
    """(uint8 (N, T, R, R) clips at 1 s intervals padded with their last
    frame, int8 (N,) statuses) of (task, action) pairs: what the datasets
    store and the GD scorers read. The workers downsample (in parallel, and
    1/16 of the bytes travel at 64 px). truncate: simulate only the steps
    the clip needs; statuses are then 2 (not known) where a run had not
    solved by its last frame (``SimulatorPool.rollouts``)."""
    rollouts = pool.rollouts(list(task_ids), actions, stride=60, max_frames=num_frames,
                             resolution=resolution, truncate=truncate)
    return pad_rollouts(rollouts.frames, num_frames, resolution), rollouts.statuses
