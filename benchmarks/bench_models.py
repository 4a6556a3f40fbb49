"""Seconds per training step of each cpu-preset family, side by side.

One Adam step (forward, backward, update) on a synthetic batch already in
memory, so the figures compare the networks alone (bench_train.py measures
the loader). Image families get (B, 3, 64, 64) first frames, video families
(B, T, 3, 64, 64) clips. Run on an otherwise idle machine: the figures are
ratios between families measured in one run.

Usage: python benchmarks/bench_models.py [--batch 32] [--steps 5] [--frames 4,8]
"""

from __future__ import annotations

import argparse
import sys
import time

import torch

from lfid.errors import run_script
from lfid.models import build_model


def seconds_per_step(name: str, inputs: torch.Tensor, steps: int, **config) -> float:
    model = build_model(name, preset="cpu", **config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step():
        optimizer.zero_grad()
        model(inputs).sum().backward()
        optimizer.step()

    for _ in range(2):  # warm-up
        step()
    started = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - started) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--frames", default="4,8", help="clip lengths for the video families")
    args = parser.parse_args()
    torch.manual_seed(0)
    print(f"torch threads: {torch.get_num_threads()}, batch {args.batch}")
    images = torch.rand(args.batch, 3, 64, 64)
    rows = [(name, "1 frame", seconds_per_step(name, images, args.steps))
            for name in ("vit", "pixel-resnet")]
    for frames in map(int, args.frames.split(",")):
        clips = torch.rand(args.batch, frames, 3, 64, 64)
        rows += [(name, f"{frames} frames", seconds_per_step(name, clips, args.steps,
                                                              num_frames=frames))
                 for name in ("timesformer", "video-resnet")]
    print(f"{'family':<14}{'input':<10}{'s/step':>8}")
    for name, shape, seconds in rows:
        print(f"{name:<14}{shape:<10}{seconds:>8.3f}")


if __name__ == "__main__":
    sys.exit(run_script(main))
