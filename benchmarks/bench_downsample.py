"""Downsampling 256 -> 224 px (the paper's resolution), three exact ways on the
same real first frames, in one run: the blockwise ``reduceat`` of bit masks
that served every non-divisible size first; the bit masks ORed in the fixed
8 -> 7 pattern of slices (the second path); and the pixel picks with one
table lookup per pair (``lfid.sim.frames.downsample`` now). All three give the
same pixels (checked here too).

Usage: python benchmarks/bench_downsample.py [--frames 512] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from lfid.errors import run_script
from lfid.sim.frames import _WINNER_OF_MASK, _or_blocks, block_starts, downsample
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template, standard_actions


def reduceat_downsample(frames: np.ndarray, size: int) -> np.ndarray:
    """The earlier path: one ``np.bitwise_or.reduceat`` per axis."""
    bits = np.left_shift(np.ones((), np.uint8), frames)
    starts = block_starts(frames.shape[-1], size)
    masks = np.bitwise_or.reduceat(np.bitwise_or.reduceat(bits, starts, axis=-2), starts, axis=-1)
    return _WINNER_OF_MASK[masks]


def mask_pattern_downsample(frames: np.ndarray, size: int) -> np.ndarray:
    """The second path: bit masks ORed slice by slice in the 8 -> 7 pattern."""
    bits = np.left_shift(np.ones((), np.uint8), frames)
    return _WINNER_OF_MASK[_or_blocks(_or_blocks(bits, size, -2), size, -1)]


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
    groups = group_by_template(get_fold("ball_within_template", 0).test)
    tasks = [ids[0] for ids in groups.values()]
    per_task = -(-args.frames // len(tasks))
    actions = standard_actions(per_task)
    with SimulatorPool(num_workers=2) as pool:
        frames = pool.first_frames([t for t in tasks for _ in actions],
                                   np.tile(actions, (len(tasks), 1))).frames[:args.frames]
    reference = reduceat_downsample(frames, 224)
    assert np.array_equal(reference, mask_pattern_downsample(frames, 224))
    assert np.array_equal(reference, downsample(frames, 224))
    rates = [frames_per_second(f, frames, args.repeats)
             for f in (reduceat_downsample, mask_pattern_downsample, downsample)]
    print(f"256 -> 224 px, {len(frames)} real first frames (25 templates), one thread, best of "
          f"{args.repeats}; identical pixels")
    for name, value in zip(("reduceat of bit masks (first)", "8 -> 7 ORs of bit masks",
                            "pixel picks + pair lookups (now)"), rates):
        print(f"  {name:34} {value:8.0f} frames/s  {value / rates[0]:5.2f}x")

if __name__ == "__main__":
    sys.exit(run_script(main))
