"""The cost of evaluating a first-frame (LfI) scorer, against the peers' way.

On the same tasks and candidates, in one run:
  (a) peers: simulate every candidate with images (stride 60) for every task,
      as RPIN's and the authors' evaluation do, then rank;
  (b) lfid: the pool renders every candidate's first frame (one simulator
      step, downsampled in the workers), the model scores them, and only the
      attempted actions are simulated.
Prints simulator calls and seconds per task for both, and the ratios.

Usage: python benchmarks/bench_evaluate.py RUN [--tasks 20] [--candidates 1000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from lfid.errors import run_script
from lfid.evaluate import EvalConfig, evaluate
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template, standard_actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run folder of an image model (lfid train)")
    parser.add_argument("--tasks", type=int, default=20)
    parser.add_argument("--candidates", type=int, default=1000)
    args = parser.parse_args()
    with SimulatorPool() as pool:
        test = get_fold("ball_within_template", 0).test
        groups = list(group_by_template(test).values())
        tasks = tuple(sorted(g[k] for k in range(4) for g in groups if k < len(g))[:args.tasks])
        actions = standard_actions(args.candidates)
        pool.statuses(list(tasks), actions[:len(tasks)])  # start workers, load the tasks

        started = time.perf_counter()
        for task in tasks:
            pool.rollouts([task] * len(actions), actions, stride=60)
        peers = time.perf_counter() - started
        peers_calls = len(tasks) * len(actions)

        scorer = ModelScorer(args.run)
        with tempfile.TemporaryDirectory() as out:
            started = time.perf_counter()
            results = evaluate(scorer, EvalConfig(candidates=args.candidates, tasks=tasks), pool, Path(out), progress=False)
            ours = time.perf_counter() - started
    n = len(tasks)
    ours_sims = results["simulations"]
    print(f"{n} test tasks of ball_within_template fold 0, {args.candidates} candidates, "
          f"{pool.num_workers} workers, scorer {scorer.name}")
    print(f"  peers: full rollouts of every candidate  {peers_calls / n:8.0f} simulations/task "
          f"{peers / n:7.2f} s/task")
    print(f"  lfid: first frames + attempts           {ours_sims / n:8.1f} simulations/task "
          f"+ {args.candidates} one-step renders, {ours / n:7.2f} s/task")
    print(f"  ratio peers / lfid: wall time {peers / ours:.1f}x, full simulations "
          f"{peers_calls / max(ours_sims, 1):.0f}x")


if __name__ == "__main__":
    sys.exit(run_script(main))
