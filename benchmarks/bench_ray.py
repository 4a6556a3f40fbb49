"""The Ray backend against the local pool, on the same pairs, in one run.

Both use every core of this machine (local pool: N workers; Ray: N actors of
one CPU each, each owning one simulator worker), are called with the whole
request at once (the way the status-cache builder and the evaluator call
them) and are timed best of ``--repeats`` after a warm-up pass that loads the
tasks in every simulator process. Prints statuses/s and rollouts/s (64 px,
4 frames, as the datasets and GD evaluation ask), the Ray/local ratios, the
rate per core through Ray, and from it the hours the whole paper's status
caches would take on a cluster of a given number of cores.

Usage: python benchmarks/bench_ray.py [--tasks 20] [--actions 300] [--repeats 2] [--cores 64,256]
"""

from __future__ import annotations

import argparse
import os
import sys

from lfid.errors import run_script
from lfid.paths import default_cache_dir, default_sim_venv
from lfid.sim.pool import SimulatorPool
from lfid.sim.ray_pool import RaySimulatorPool, connect

from bench_simulator import best_of, pairs

# The status caches of the whole paper: 100k standard actions for each of the
# 2,500 PHYRE-B tasks (one cache serves every setup and fold).
PAPER_CACHE_SIMULATIONS = 2500 * 100_000


def rates(pool, task_ids, actions, repeats: int) -> tuple:
    n = len(task_ids)
    statuses = best_of(repeats, lambda: pool.statuses(task_ids, actions))
    rollouts = best_of(repeats, lambda: pool.rollouts(task_ids, actions, max_frames=4,
                                                      resolution=64))
    return n / statuses, n / rollouts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=20)
    parser.add_argument("--actions", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--cores", default="64,256", help="cluster sizes to extrapolate to")
    args = parser.parse_args()
    cache_dir, venv = default_cache_dir(), default_sim_venv()
    cores = len(os.sched_getaffinity(0))
    task_ids, actions = pairs(args.tasks, args.actions, cache_dir)
    with SimulatorPool(num_workers=cores, venv=venv) as pool:
        local = rates(pool, task_ids, actions, args.repeats)
    ray = connect("local")
    with RaySimulatorPool(num_actors=cores, venv=venv) as pool:
        remote = rates(pool, task_ids, actions, args.repeats)
    ray.shutdown()
    print(f"{len(task_ids)} pairs ({args.tasks} tasks x {args.actions} standard actions), "
          f"{cores} cores, best of {args.repeats}, one call each")
    print(f"{'':22} {'statuses/s':>11} {'rollouts/s':>11}")
    print(f"{'local pool':22} {local[0]:11.0f} {local[1]:11.0f}")
    print(f"{'Ray actors':22} {remote[0]:11.0f} {remote[1]:11.0f}")
    print(f"{'ratio Ray / local':22} {remote[0] / local[0]:11.2f} {remote[1] / local[1]:11.2f}")
    per_core = remote[0] / cores
    print(f"through Ray: {per_core:.0f} status simulations/s per core")
    for n in (int(c) for c in args.cores.split(",")):
        hours = PAPER_CACHE_SIMULATIONS / (per_core * n) / 3600
        print(f"  the paper's status caches (2,500 tasks x 100k actions) on {n} cores: "
              f"{hours:.1f} h")


if __name__ == "__main__":
    sys.exit(run_script(main))
