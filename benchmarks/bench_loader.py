"""The training loader at the paper's 224 px: the earlier path (one prefetch
thread turning colour indices into float32 RGB on the CPU, then copying it)
against the new one (DataLoader worker processes shipping uint8 indices,
RGB made on the training device), delivering to a null model, in one run.

On this CPU-only machine the "device" is the CPU, so the new path's RGB step
runs here too; the uint8 rate (what the workers deliver, before any RGB) is
what a GPU node's loader is bound by, since there the lookup runs on the GPU.

Usage: python benchmarks/bench_loader.py DATASET [--batch 64] [--batches 40] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from lfid.data.dataset import PhyreSamples
from lfid.data.loader import IndexBatches, device_batches
from lfid.errors import run_script
from lfid.overlap import prefetched


def rate(batches_out, batch: int) -> float:
    started, count = None, 0
    for i, item in enumerate(batches_out):
        if i == 2:  # warm-up excluded (worker start, first pages)
            started, count = time.perf_counter(), 0
        count += batch
        del item
    return count / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--batches", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--mode", default="image", choices=("image", "clip"))
    parser.add_argument("--frames", type=int, default=8)
    args = parser.parse_args()
    data = PhyreSamples(args.dataset, mode=args.mode,
                        num_frames=args.frames if args.mode == "clip" else 1, augment=True)
    order = np.random.default_rng(0).permutation(len(data))
    batches = [np.resize(order, args.batch * args.batches)[s:s + args.batch]
               for s in range(0, args.batch * args.batches, args.batch)]
    cpu = torch.device("cpu")
    old = rate(prefetched(lambda b=b: data.__getitems__(b) for b in batches), args.batch)
    new = rate(device_batches(data, batches, cpu, args.workers), args.batch)
    raw = rate(iter(DataLoader(IndexBatches(data, batches), batch_size=None,
                               num_workers=args.workers, prefetch_factor=2)), args.batch)
    unit = "images" if args.mode == "image" else f"{args.frames}-frame clips"
    print(f"{data.resolution} px {unit}, batches of {args.batch}, {args.batches} batches, "
          f"{args.workers} workers, {torch.get_num_threads()} torch threads")
    print(f"  before: thread, float32 RGB on the CPU   {old:9.0f} {unit}/s")
    print(f"  now, RGB on this CPU                     {new:9.0f} {unit}/s  ({new / old:.2f}x)")
    print(f"  now, uint8 delivered (GPU-bound rate)    {raw:9.0f} {unit}/s  ({raw / old:.2f}x), "
          f"{raw / args.workers:.0f} per worker")


if __name__ == "__main__":
    sys.exit(run_script(main))
