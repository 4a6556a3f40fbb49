"""The sample store at the paper's presets: bytes per sample, extrapolated to
all of PHYRE-B, and the loader reading it, against the earlier layout (raw
uint8 frames in memory-mapped arrays, RGB made by one prefetch thread), in
one run.

1. Bytes: one task per template (the first of each in the status cache)
   built at paper-lfi (224 px first frames) and paper-lfd (224 px, 8 frames),
   choosing among the cache's actions. The paper's sample counts come from
   100k actions: per task min(1000, solved) + min(1000, unsolved) for
   paper-lfi, min(100, .) + min(100, .) for paper-lfd, with each task's
   solved share taken from its template's tasks in the cache.
2. Loader: 224 px images and 8-frame clips delivered to a null model; the
   earlier path over a raw copy of the same samples (what the old store held)
   against the store through DataLoader workers shipping uint8 indices.

Usage: python benchmarks/bench_store.py [--status-cache DIR] [--workers 2] [--batches 30]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench_loader import rate  # the same timing as the loader benchmark
from lfid.data.build import build_dataset, preset
from lfid.data.cache import StatusCache
from lfid.data.dataset import PhyreSamples, frames_to_tensor
from lfid.data.loader import IndexBatches
from lfid.errors import run_script
from lfid.overlap import prefetched
from lfid.paths import default_cache_dir
from lfid.phyre_b import ball_task_ids, template_of
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold

ALL_TASKS = 2500


def paper_counts(cache: StatusCache, tasks: list) -> dict:
    """Expected samples per task of each paper preset over all of PHYRE-B,
    from the solved share of each template's cached tasks."""
    shares = {}
    for task in tasks:
        statuses = cache.statuses(task)
        shares.setdefault(template_of(task), []).append(
            ((statuses == 1).mean(), (statuses == -1).mean()))
    per_template = ALL_TASKS / 25
    out = {}
    for name, cap in (("paper-lfi", 1000), ("paper-lfd", 100)):
        total = 0.0
        for rows in shares.values():
            solved, unsolved = np.mean(rows, axis=0)
            total += per_template * (min(cap, 100_000 * solved) + min(cap, 100_000 * unsolved))
        out[name] = total
    return out


def loader_rates(data: PhyreSamples, raw: np.ndarray, batch: int, batches: int,
                 workers: int) -> tuple:
    """(old, new) samples/s: raw memmap + float RGB in a thread; the store
    through ``workers`` DataLoader processes, uint8."""
    from torch.utils.data import DataLoader

    order = np.random.default_rng(0).permutation(len(data))
    index_batches = [np.sort(np.resize(order, batch * batches)[s:s + batch])
                     for s in range(0, batch * batches, batch)]

    def old_batch(b):
        return frames_to_tensor(np.asarray(raw[b, :data.num_frames]))

    old = rate(prefetched(lambda b=b: old_batch(b) for b in index_batches), batch)
    new = rate(iter(DataLoader(IndexBatches(data, index_batches), batch_size=None,
                               num_workers=workers, prefetch_factor=4)), batch)
    return old, new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--status-cache", type=Path, default=None)
    parser.add_argument("--actions", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--batches", type=int, default=30)
    args = parser.parse_args()
    cache_dir = default_cache_dir()
    cache = StatusCache(args.status_cache or cache_dir / "status", args.actions)
    cached = [t for t in ball_task_ids() if cache.has(t)]
    counts = paper_counts(cache, cached)
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp, SimulatorPool() as pool:
        training = set(get_fold("ball_within_template", 0).split("train+dev"))
        usable = [t for t in reversed(cached) if t in training]
        tasks = tuple(sorted({template_of(t): t for t in usable}.values()))
        if len(tasks) < 25:
            raise SystemExit(f"the status cache holds {len(tasks)} of the 25 templates among "
                             f"within fold 0's train + dev tasks; build it for one task of each "
                             f"first (`lfid cache build`).")
        print(f"{len(tasks)} tasks (one per template), {args.actions} cached actions each; "
              f"{os.cpu_count()} cores, {args.workers} loader workers, torch threads "
              f"{torch.get_num_threads()}")
        for name in ("paper-lfi", "paper-lfd"):
            config = preset(name, split="train+dev", tasks=tasks, num_actions=args.actions)
            started = time.perf_counter()
            manifest = build_dataset(config, Path(tmp) / name, cache, pool,
                                     progress=False)
            seconds = time.perf_counter() - started
            per_sample = manifest["stored_bytes"] / manifest["samples"]
            raw_per_sample = manifest["raw_bytes"] / manifest["samples"]
            extrapolated = counts[name] * per_sample
            total += extrapolated
            print(f"{name}: {manifest['samples']} samples built in {seconds:.0f} s; "
                  f"{raw_per_sample:,.0f} raw bytes per sample, {per_sample:,.0f} stored "
                  f"({raw_per_sample / per_sample:.0f}x); all of PHYRE-B, about "
                  f"{counts[name] / 1e6:.2f} M samples: {extrapolated / 2 ** 30:.2f} GiB stored, "
                  f"{counts[name] * raw_per_sample / 2 ** 30:.0f} GiB raw")
            data = PhyreSamples(Path(tmp) / name, mode="clip", num_frames=config.frames)
            raw = np.lib.format.open_memmap(Path(tmp) / f"{name}-raw.npy", mode="w+",
                                            dtype=np.uint8, shape=(len(data), config.frames,
                                                                   224, 224))
            for start in range(0, len(data), 256):
                rows = np.arange(start, min(start + 256, len(data)))
                raw[rows] = data.colour_frames(rows)
            raw.flush()
            unit = "images" if config.frames == 1 else "8-frame clips"
            old, new = loader_rates(data, raw, args.batch, args.batches, args.workers)
            print(f"  loader, {unit}/s: before (raw memmap, float32 RGB in one thread) "
                  f"{old:,.0f}; now (store, uint8 from {args.workers} workers) {new:,.0f} "
                  f"({new / old:.2f}x; {new / args.workers:,.0f} per worker)")
    print(f"all of PHYRE-B at paper-lfi + paper-lfd: {total / 2 ** 30:.2f} GiB stored")


if __name__ == "__main__":
    sys.exit(run_script(main))
