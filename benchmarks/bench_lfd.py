"""LfD throughput: training samples/s of the CPU TimeSformer (T = 4) and
PredRNN presets on a real clip dataset, and the cost of evaluating a GD run
(every candidate's rollout must be simulated) per task at the default 10,000
candidates.

Usage: python benchmarks/bench_lfd.py DATASET GD_RUN [--steps 20] [--batch 32] [--candidates 10000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

from lfid.data.dataset import BalancedSampler, PhyreSamples
from lfid.errors import run_script
from lfid.evaluate import EvalConfig, evaluate
from lfid.models import build_model
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold

from bench_train import steps_per_second  # the same timed training step, beside this script


def samples_per_second(model, data, steps: int, batch: int) -> float:
    order = BalancedSampler(data.labels, seed=0).epoch_indices()
    loads = [lambda s=s: data.__getitems__(order[s:s + batch]) for s in range(0, steps * batch, batch)]
    return steps_per_second(model, loads, torch.device("cpu"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("gd_run", type=Path)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--candidates", type=int, default=10_000)
    args = parser.parse_args()
    data = PhyreSamples(args.dataset, mode="clip", num_frames=4)
    print(f"training on {args.dataset.name} (64 px clips of 4 frames, batch {args.batch}, "
          f"{torch.get_num_threads()} threads):")
    for name, config in (("timesformer", {"num_frames": 4}), ("predrnn", {}), ("ad", {})):
        torch.manual_seed(0)
        rate = samples_per_second(build_model(name, preset="cpu", **config), data, args.steps,
                                  args.batch)
        print(f"  {name:12} {rate:8.0f} samples/s")

    with SimulatorPool() as pool, tempfile.TemporaryDirectory() as out:
        task = get_fold("ball_within_template", 0).test[0]
        scorer = ModelScorer(args.gd_run)
        pool.statuses([task], [[0.5, 0.5, 0.5]])
        started = time.perf_counter()
        results = evaluate(scorer, EvalConfig(candidates=args.candidates, tasks=(task,)), pool, Path(out), progress=False)
        seconds = time.perf_counter() - started
    print(f"GD evaluation ({scorer.name}, {scorer.max_frames} frames, {pool.num_workers} workers), "
          f"one task, {args.candidates} candidates:")
    print(f"  {results['scoring_inputs_per_task']} rollouts simulated for scoring, "
          f"{results['simulations']} more for attempts, {seconds:.1f} s per task")


if __name__ == "__main__":
    sys.exit(run_script(main))
