"""Downsampling 256 -> 224 px (the paper's resolution): the blockwise
``reduceat`` that served every non-divisible size before, against the fixed
8 -> 7 pattern of slice-wise ORs (``lfid.sim.frames``), on the same real
first frames, in one run. Both give the same pixels (checked here too).

Usage: python benchmarks/bench_downsample.py [--frames 512] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lfid.paths import default_cache_dir
from lfid.sim.frames import _WINNER_OF_MASK, block_starts, downsample
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template, standard_actions


def reduceat_downsample(frames: np.ndarray, size: int) -> np.ndarray:
    """The earlier path: one ``np.bitwise_or.reduceat`` per axis."""
    bits = np.left_shift(np.ones((), np.uint8), frames)
    starts = block_starts(frames.shape[-1], size)
    masks = np.bitwise_or.reduceat(np.bitwise_or.reduceat(bits, starts, axis=-2), starts, axis=-1)
    return _WINNER_OF_MASK[masks]


def frames_per_second(function, frames, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        function(frames, 224)
        best = min(best, time.perf_counter() - started)
    return len(frames) / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cache_dir = default_cache_dir()
    groups = group_by_template(get_fold("ball_within_template", 0, cache_dir).test)
    tasks = [ids[0] for ids in groups.values()]
    per_task = -(-args.frames // len(tasks))
    actions = standard_actions(per_task)
    with SimulatorPool(num_workers=2, cache_dir=cache_dir) as pool:
        frames = pool.first_frames([t for t in tasks for _ in actions],
                                   np.tile(actions, (len(tasks), 1))).frames[:args.frames]
    assert np.array_equal(reduceat_downsample(frames, 224), downsample(frames, 224))
    before = frames_per_second(reduceat_downsample, frames, args.repeats)
    after = frames_per_second(downsample, frames, args.repeats)
    print(f"256 -> 224 px, {len(frames)} real first frames (25 templates), one thread, best of "
          f"{args.repeats}; identical pixels")
    print(f"  reduceat blocks (before)   {before:8.0f} frames/s")
    print(f"  8 -> 7 pattern (now)       {after:8.0f} frames/s")
    print(f"  ratio                      {after / before:8.2f}x")


if __name__ == "__main__":
    main()
