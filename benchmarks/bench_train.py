"""Training and scoring throughput of a CPU-preset model, measured side by side.

1. Training: samples/s of the training step (forward, backward, Adam) fed by
   the real dataset (PhyreSamples over memory-mapped shards, balanced
   sampler) against the same model fed synthetic tensors already in memory.
   The ratio is the loader's overhead (target >= 0.9).
2. Scoring candidates for evaluation: candidates/s of first frames from the
   pool (one simulator step each; at 256 px, and downsampled in the workers
   to the model's resolution as the evaluator asks), of the model alone on
   frames in memory, and end to end; full simulation for comparison.

Usage: python benchmarks/bench_train.py DATASET [--model vit] [--steps 60] [--batch 32]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lfid.data.dataset import BalancedSampler, PhyreSamples
from lfid.errors import run_script
from lfid.models import build_model
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, standard_actions
from lfid.overlap import prefetched
from lfid.train import TrainConfig, TrainingObjective, train


def steps_per_second(model, batches, device) -> float:
    """Samples/s of the training step, batches loaded the way the loop loads them."""
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    objective = TrainingObjective(model, "fp32", device)
    samples = 0
    started = None
    for i, (x, y) in enumerate(prefetched(batches)):
        if i == 5:  # warm-up steps excluded
            started, samples = time.perf_counter(), 0
        loss = objective(x.to(device), y.to(device))["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        samples += len(y)
    return samples / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--model", default="vit")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--candidates", type=int, default=2000)
    args = parser.parse_args()
    device = torch.device("cpu")
    data = PhyreSamples(args.dataset, mode="image")
    sampler = BalancedSampler(data.labels, seed=0)
    order = sampler.epoch_indices()
    real_batches = [lambda s=s: data.__getitems__(order[s:s + args.batch])
                    for s in range(0, args.steps * args.batch, args.batch)]
    x0, y0 = data.__getitems__(order[:args.batch])
    synthetic = [lambda: (x0, y0)] * args.steps

    real, fake = 0.0, 0.0
    for _ in range(2):  # alternate, best of 2: the first pass also pages the memory maps in
        torch.manual_seed(0)
        real = max(real, steps_per_second(build_model(args.model, preset="cpu"), real_batches,
                                          device))
        torch.manual_seed(0)
        fake = max(fake, steps_per_second(build_model(args.model, preset="cpu"), synthetic,
                                          device))
    print(f"training {args.model} (cpu preset, {data.resolution} px, batch {args.batch}, "
          f"{torch.get_num_threads()} threads):")
    print(f"  real dataset      {real:9.0f} samples/s")
    print(f"  synthetic tensors {fake:9.0f} samples/s")
    print(f"  ratio             {real / fake:9.2f}")

    with SimulatorPool() as pool:
        run = Path(args.dataset).parent / f"bench-{args.model}-run"
        train(TrainConfig(train_data=str(args.dataset), model=args.model, max_steps=2,
                          batch_size=args.batch), run, resume="auto", progress=False)
        scorer = ModelScorer(run)
        task = get_fold("ball_within_template", 0).test[0]
        actions = standard_actions(args.candidates)
        tasks = [task] * len(actions)
        pool.first_frames(tasks[:100], actions[:100])  # load the task in the workers
        started = time.perf_counter()
        pool.first_frames(tasks, actions)
        render_native = time.perf_counter() - started
        started = time.perf_counter()
        inputs = pool.first_frames(tasks, actions, resolution=scorer.resolution)  # as evaluate does
        render = time.perf_counter() - started
        started = time.perf_counter()
        scorer.score(tasks, np.arange(len(actions)), actions, inputs)
        model_only = time.perf_counter() - started
        started = time.perf_counter()
        pool.statuses(tasks, actions)
        simulate = time.perf_counter() - started
    n = len(actions)
    print(f"scoring {n} candidates of one task ({pool.num_workers} simulator workers):")
    print(f"  first frames at 256 px             {n / render_native:9.0f} candidates/s")
    print(f"  first frames at {scorer.resolution} px (workers)     {n / render:9.0f} candidates/s")
    print(f"  model on frames in memory          {n / model_only:9.0f} candidates/s")
    print(f"  end to end                         {n / (render + model_only):9.0f} candidates/s")
    print(f"  full simulation, for comparison    {n / simulate:9.0f} candidates/s")


if __name__ == "__main__":
    sys.exit(run_script(main))
