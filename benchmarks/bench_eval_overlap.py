"""Scoring candidates at 224 px: the earlier loop against the overlapped one,
in one run, for an LfI model (ViT, first frames) and GD on 4 frames
(TimeSformer, rollouts).

  before: task by task, each task's candidates in chunks; the pool renders
          or rolls out a chunk, then the model scores it, one after the other.
  now:    ``lfid.evaluate.score_tasks``: chunks across tasks, the pool
          working on the next chunk in a background thread while the model
          scores the current one.

The models are the cpu-preset families at 224 px after one training step
(scoring cost does not depend on the weights). Prints candidates/s.

Usage: python benchmarks/bench_eval_overlap.py [--tasks 6] [--candidates 500]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lfid.data.build import DataConfig, build_dataset
from lfid.data.cache import StatusCache, build_status_cache
from lfid.errors import run_script
from lfid.evaluate import fetch_inputs, rank_candidates, score_tasks
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template, standard_actions
from lfid.train import TrainConfig, train


def score_task_by_task(scorer, tasks, candidates, pool, chunk: int = 2048) -> dict:
    """The loop ``score_tasks`` replaced (kept here only to time it)."""
    orders = {}
    for task in tasks:
        scores = np.empty(len(candidates))
        for start in range(0, len(candidates), chunk):
            indices = np.arange(start, min(start + chunk, len(candidates)))
            ids = [task] * len(indices)
            inputs = fetch_inputs(pool, scorer, ids, candidates[indices])
            scores[indices] = scorer.score(ids, indices, candidates[indices], inputs)
        orders[task] = rank_candidates(scores)
    return orders


def one_step_run(folder: Path, data: Path, model: str, frames: int) -> Path:
    clip = model == "timesformer"
    config = {"preset": "cpu", "image_size": 224, **({"num_frames": frames} if clip else {})}
    train(TrainConfig(train_data=str(data), model=model, input="clip" if clip else "image",
                      num_frames=frames if clip else 1, model_config=config, max_steps=1,
                      batch_size=4, epochs=1, log_every=1), folder, progress=False)
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=6)
    parser.add_argument("--candidates", type=int, default=500)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, SimulatorPool() as pool:
        tmp = Path(tmp)
        test = get_fold("ball_within_template", 0).test
        tasks = [ids[0] for ids in group_by_template(test).values()][:args.tasks]
        cache = StatusCache(tmp / "status", 100, create=True)
        build_status_cache(cache, tasks[:2], pool, progress=False)
        data = tmp / "data"
        build_dataset(DataConfig(split="test", tasks=tuple(tasks[:2]), num_actions=100,
                                 positives=4, negatives=4, resolution=224, frames=4),
                      data, cache, pool, progress=False)
        candidates = standard_actions(args.candidates)
        print(f"{len(tasks)} test tasks x {args.candidates} candidates, 224 px, "
              f"{pool.num_workers} simulator workers")
        for label, model, frames in (("LfI (ViT, first frames)", "vit", 1),
                                     ("GD 4 frames (TimeSformer, rollouts)", "timesformer", 4)):
            scorer = ModelScorer(one_step_run(tmp / model, data, model, frames))
            score_tasks(scorer, tasks[:1], candidates[:64], pool, progress=False)  # warm-up
            started = time.perf_counter()
            before = score_task_by_task(scorer, tasks, candidates, pool)
            old = len(tasks) * len(candidates) / (time.perf_counter() - started)
            started = time.perf_counter()
            after, _ = score_tasks(scorer, tasks, candidates, pool, progress=False)
            new = len(tasks) * len(candidates) / (time.perf_counter() - started)
            same = all(np.array_equal(before[t], after[t]) for t in tasks)
            print(f"  {label}: before {old:,.0f} candidates/s, now {new:,.0f} "
                  f"({new / old:.2f}x); same orders: {same}")


if __name__ == "__main__":
    sys.exit(run_script(main))
