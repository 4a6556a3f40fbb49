"""Simulator throughput: a plain phyre loop against SimulatorPool with 1 and 2
workers, on the same ~2,000 (task, action) pairs, measured in one run.

Prints simulations per second for statuses (no images) and rollouts (frames
every 60 steps) and the ratios pool/plain. Each figure is the best of
``--repeats`` rounds, each round timing the loop, then the pools, one pass
each, so that drift of the machine's speed hits all three alike; the pools
first take one untimed pass (which loads the tasks in every worker, as
phyre's own initialisation does for the loop).
The pool is called with ``--batch`` pairs at a time and each answer is let go
before the next call, as a consumer such as the dataset builder does (and as
the plain loop drops each rollout's images): holding all 2,000 rollouts
(1.7 GB of frames) at once makes the kernel find fresh memory for every chunk.

At ``--resolution`` below 256 the plain loop downsamples each rollout with
lfid's function, as the pool's workers do before sending frames.

``--truncated 4,8`` adds, for the pool with 2 workers, rollouts cut to that
many frames simulated in full (then cut) against truncated (only the steps
those frames need, ``SimulatorPool.rollouts(truncate=True)``), as GD scoring
reads them.

Usage: python benchmarks/bench_simulator.py [--tasks 20] [--actions 100] [--repeats 3] [--batch 200] [--resolution 256] [--truncated 4,8]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from lfid.errors import run_script
from lfid.paths import default_cache_dir, default_sim_venv
from lfid.sim.environment import require_sim_python
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template, standard_actions

LOOP = Path(__file__).with_name("phyre_loop.py")


def pairs(num_tasks: int, num_actions: int, cache_dir: Path):
    """``num_tasks`` test tasks of fold 0, spread over all templates, each with
    the first ``num_actions`` standard actions."""
    groups = group_by_template(get_fold("ball_within_template", 0).test)
    tasks = [ids[k] for k in range(100) for ids in groups.values() if k < len(ids)][:num_tasks]
    actions = standard_actions(num_actions)
    return [t for t in tasks for _ in actions], np.tile(actions, (len(tasks), 1))


def plain_loops(venv: Path, request: str, count: int) -> list:
    """Timings of ``count`` plain phyre loops run at the same time."""
    python = str(require_sim_python(venv))
    loops = [subprocess.Popen([python, str(LOOP)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True) for _ in range(count)]
    for loop in loops:
        loop.stdin.write(request)
        loop.stdin.close()
    timings = [json.loads(loop.stdout.read()) for loop in loops]
    if any(loop.wait() for loop in loops):
        raise SystemExit("the plain phyre loop failed")
    return timings


def timed(work) -> float:
    """Seconds one call of ``work()`` takes."""
    started = time.perf_counter()
    work()
    return time.perf_counter() - started


def best_of(repeats: int, work) -> float:
    work()  # warm-up: every worker loads its tasks
    return min(timed(work) for _ in range(repeats))


def fresh_memory_rates(megabytes: int = 20, copies: int = 40) -> tuple[float, float]:
    """GB/s of copying ``megabytes`` into new arrays that are kept (fresh pages
    every time) and into new arrays that are freed at once (reused pages): the
    cost a consumer of rollouts pays for memory it has not touched before."""
    source = np.ones(megabytes << 20, np.uint8)
    kept = []
    started = time.perf_counter()
    for _ in range(copies):
        kept.append(source.copy())
    fresh = copies * source.nbytes / 1e9 / (time.perf_counter() - started)
    kept.clear()
    started = time.perf_counter()
    for _ in range(copies):
        copy = source.copy()
        del copy
    reused = copies * source.nbytes / 1e9 / (time.perf_counter() - started)
    return fresh, reused


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=20)
    parser.add_argument("--actions", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--batch", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--truncated", default="", help="comma-separated frame counts")
    args = parser.parse_args()
    cache_dir, venv = default_cache_dir(), default_sim_venv()
    task_ids, actions = pairs(args.tasks, args.actions, cache_dir)
    n = len(task_ids)

    request = json.dumps({"task_ids": task_ids, "actions": actions.tolist(),
                          "repeats": 1, "resolution": args.resolution})
    names = ["plain phyre loop", "pool, 1 worker", "pool, 2 workers", "2 plain loops at once"]
    best = {name: [float("inf"), float("inf")] for name in names}

    def keep(name, status_s, rollout_s):
        best[name] = [min(best[name][0], status_s), min(best[name][1], rollout_s)]

    with SimulatorPool(num_workers=1, venv=venv) as one, \
            SimulatorPool(num_workers=2, venv=venv) as two:
        pools = {"pool, 1 worker": one, "pool, 2 workers": two}

        def run(method, **kwargs):
            for k in range(0, n, args.batch):
                method(task_ids[k:k + args.batch], actions[k:k + args.batch], **kwargs)

        for pool in pools.values():  # warm-up: every worker loads its tasks
            run(pool.statuses)
            run(pool.rollouts, stride=60, resolution=args.resolution)
        # Rounds interleave the three, and each keeps its best: this machine's
        # speed drifts by a third over minutes, which would skew ratios of
        # figures taken one after the other.
        for _ in range(args.repeats):
            plain = plain_loops(venv, request, 1)[0]
            keep(names[0], plain["statuses_s"], plain["rollouts_s"])
            # The ceiling for 2 workers: two plain loops at once, each on all pairs
            # (seconds per n pairs, from their summed rates).
            side = plain_loops(venv, request, 2)
            keep(names[3], 1 / sum(1 / t["statuses_s"] for t in side),
                 1 / sum(1 / t["rollouts_s"] for t in side))
            for name, pool in pools.items():
                keep(name, timed(lambda: run(pool.statuses)),
                     timed(lambda: run(pool.rollouts, stride=60, resolution=args.resolution)))
    rows = {name: tuple(best[name]) for name in names}

    with SimulatorPool(num_workers=1, venv=venv) as pool:
        rollout_sample = pool.rollouts(task_ids[:200], actions[:200])
    base_status, base_rollout = rows["plain phyre loop"]
    print(f"{n} pairs ({args.tasks} tasks x {args.actions} standard actions), "
          f"best of {args.repeats}, pool calls of {args.batch} pairs, rollouts at "
          f"{args.resolution} px")
    print(f"{'':18} {'statuses/s':>11} {'ratio':>6} {'rollouts/s':>11} {'ratio':>6}")
    for name, (status_s, rollout_s) in rows.items():
        print(f"{name:18} {n / status_s:11.0f} {base_status / status_s:6.2f} "
              f"{n / rollout_s:11.0f} {base_rollout / rollout_s:6.2f}")
    for frames in [int(f) for f in args.truncated.split(",") if f]:
        with SimulatorPool(num_workers=2, venv=venv) as pool:
            def cut(truncate):
                for k in range(0, n, args.batch):
                    pool.rollouts(task_ids[k:k + args.batch], actions[k:k + args.batch],
                                  stride=60, max_frames=frames, resolution=args.resolution,
                                  truncate=truncate)

            full, truncated = (best_of(args.repeats, lambda t=t: cut(t)) for t in (False, True))
        print(f"pool, 2 workers, {frames} frames: {n / full:.0f} rollouts/s simulated in full, "
              f"{n / truncated:.0f} truncated ({full / truncated:.2f}x)")
    fresh, reused = fresh_memory_rates()
    frames_mb = sum(len(f) for f in rollout_sample.frames) * 256 * 256 / 1e6
    print(f"rollout frames: {frames_mb / len(rollout_sample.frames):.2f} MB per pair; copying "
          f"into fresh memory {fresh:.2f} GB/s, into reused memory {reused:.2f} GB/s")


if __name__ == "__main__":
    sys.exit(run_script(main))
