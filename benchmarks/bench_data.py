"""Data-stage throughput, measured side by side in one run.

1. Loading: the same ~200 samples into (B, 3, R, R) batches by (a) a loader
   that re-simulates each sample in __getitem__ as the peers' loaders do (a
   plain phyre loop in the simulator venv: simulate, first frame, palette,
   nearest resize; one pass), and (b) lfid's PhyreSamples over the built
   dataset (best of 3 passes).
2. Status-cache build: statuses per second of ``build_status_cache`` (pool,
   all cores) against a plain single-process phyre loop on the same pairs.

Usage: python benchmarks/bench_data.py DATASET [--samples 200] [--batch 32]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lfid.data.cache import StatusCache, build_status_cache
from lfid.data.dataset import PhyreSamples
from lfid.errors import run_script
from lfid.paths import default_sim_venv
from lfid.sim.environment import require_sim_python
from lfid.sim.pool import SimulatorPool
from lfid.tasks import standard_actions

HERE = Path(__file__).parent


def run_in_sim_venv(script: str, request: dict) -> dict:
    python = str(require_sim_python(default_sim_venv()))
    done = subprocess.run([python, str(HERE / script)], input=json.dumps(request),
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--cache-tasks", type=int, default=20)
    parser.add_argument("--cache-actions", type=int, default=100)
    args = parser.parse_args()

    data = PhyreSamples(args.dataset, mode="image")
    indices = np.random.default_rng(0).choice(len(data), min(args.samples, len(data)),
                                              replace=False)
    task_ids = [data.task_id(i) for i in indices]
    peer = run_in_sim_venv("peer_loader.py", {
        "task_ids": task_ids, "actions": data.actions[indices].tolist(),
        "resolution": data.resolution, "batch": args.batch})["seconds"]
    ours = float("inf")
    for _ in range(3):  # best of 3: the first pass also pages the memory maps in
        started = time.perf_counter()
        for start in range(0, len(indices), args.batch):
            x, _ = data.__getitems__(indices[start:start + args.batch])
        ours = min(ours, time.perf_counter() - started)
    n = len(indices)
    print(f"loading {n} samples into ({args.batch}, 3, {data.resolution}, {data.resolution}) "
          f"batches:")
    print(f"  re-simulating loader (peers)  {n / peer:10.0f} samples/s")
    print(f"  lfid PhyreSamples             {n / ours:10.0f} samples/s")
    print(f"  ratio lfid / re-simulating    {peer / ours:10.1f}x")

    tasks = sorted(set(data.task_id(i) for i in range(len(data))))[:args.cache_tasks]
    actions = standard_actions(args.cache_actions)
    pairs = len(tasks) * len(actions)
    plain = run_in_sim_venv("phyre_loop.py", {
        "task_ids": [t for t in tasks for _ in actions],
        "actions": np.tile(actions, (len(tasks), 1)).tolist(), "repeats": 1})["statuses_s"]
    with SimulatorPool() as pool, tempfile.TemporaryDirectory() as root:
        pool.statuses(tasks, actions[:len(tasks)])  # start and load the tasks, as the loop does
        cache = StatusCache(Path(root), args.cache_actions, create=True)
        started = time.perf_counter()
        build_status_cache(cache, tasks, pool, use_official=False, progress=False)
        built = time.perf_counter() - started
        workers = pool.num_workers
    print(f"status cache of {len(tasks)} tasks x {len(actions)} actions ({pairs} simulations):")
    print(f"  plain phyre loop, 1 process   {pairs / plain:10.0f} simulations/s")
    print(f"  lfid cache build, {workers} workers  {pairs / built:10.0f} simulations/s")
    print(f"  ratio                         {plain / built:10.2f}x")


if __name__ == "__main__":
    sys.exit(run_script(main))
