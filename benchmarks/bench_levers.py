"""The throughput levers in the real training loop and scorer, side by side.

For the pixel ResNet (LfI, first frames) and the video CNN on 4 frames (GD,
clips), at the cpu preset: ``lfid.train.train`` for N steps on a small real
dataset, and ``ModelScorer.score`` on frames in memory, each plain and with
``channels_last``, in rounds within one process whose order alternates
(plain first, then the lever first, ...), since a process's first runs are
slower than its later ones; each run's figures are printed, then the medians
and their ratio. The datasets are built first
from a few real tasks (the simulator venv is needed), in FOLDER.

    python benchmarks/bench_levers.py FOLDER [--steps 200] [--candidates 2048] [--rounds 4]

Run it alone: another process on the cores lowers every figure.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from lfid.data.build import DataConfig, build_dataset
from lfid.data.cache import StatusCache, build_status_cache
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold
from lfid.train import TrainConfig, train

# (label, family, model options, input, frames)
FAMILIES = (("pixel ResNet (LfI)", "pixel-resnet", {}, "image", 1),
            ("video CNN, 4 frames (GD)", "video-resnet", {"num_frames": 4}, "clip", 4))


def datasets(folder: Path) -> dict:
    """A first-frame and a 4-frame clip dataset of 8 training tasks (64 px)."""
    fold = get_fold("ball_within_template", 0)
    tasks = tuple(sorted(next(t for t in fold.train if t.startswith(f"{p:05d}"))
                         for p in range(8)))
    out = {}
    with SimulatorPool() as pool:
        cache = StatusCache(folder / "status", 500, create=True,
                            phyre_version=pool.versions()["phyre"])
        build_status_cache(cache, tasks, pool, progress=False)
        for kind, frames in (("image", 1), ("clip", 4)):
            config = DataConfig(split="train", tasks=tasks, num_actions=500, positives=32,
                                negatives=32, resolution=64, frames=frames)
            if not (folder / kind / "manifest.json").exists():
                build_dataset(config, folder / kind, cache, pool, progress=False)
            out[kind] = folder / kind
    return out


def training_rate(config: TrainConfig, run: Path) -> float:
    """Optimizer steps/s of one fresh run (its recorded seconds)."""
    summary = train(config, run, resume="never", progress=False)
    return summary["steps"] / summary["seconds"]


def scoring_rate(scorer: ModelScorer, frames: np.ndarray, repeats: int = 2) -> float:
    """Candidates/s of ``scorer.score`` on uint8 frames (N, T, 64, 64) in memory."""
    inputs = type("Inputs", (), {"frames": frames[:, 0] if frames.shape[1] == 1 else
                                 list(frames)})()
    scorer.score(None, None, None, inputs)  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        scorer.score(None, None, None, inputs)
    return repeats * len(frames) / (time.perf_counter() - started)


def main() -> None:
    import statistics

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--candidates", type=int, default=2048)
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args()
    data = datasets(args.folder)
    rng = np.random.default_rng(0)
    print(f"{torch.get_num_threads()} threads; batch 32 (cpu recipe); {args.rounds} rounds, the "
          f"order alternating; medians, and their ratio to the plain one")
    rows = []
    for label, family, options, kind, frames in FAMILIES:
        runs = {False: [], True: []}
        for number in range(args.rounds):
            for lever in ((False, True) if number % 2 == 0 else (True, False)):
                config = TrainConfig(train_data=str(data[kind]), model=family,
                                     model_config={"preset": "cpu", **options}, input=kind,
                                     num_frames=frames, max_steps=args.steps, batch_size=32,
                                     channels_last=lever, log_every=50,
                                     checkpoint_every=10 * args.steps)
                run = args.folder / f"run-{family}-{'cl' if lever else 'plain'}-{number}"
                steps = training_rate(config, run)
                clips = rng.integers(0, 7, (args.candidates, frames, 64, 64)).astype(np.uint8)
                scored = scoring_rate(ModelScorer(run), clips)
                runs[lever].append((steps, scored))
                print(f"  {label}, round {number}, {'channels_last' if lever else 'plain'}: "
                      f"{steps:.2f} steps/s, {scored:,.0f} candidates/s", flush=True)
        medians = {lever: tuple(statistics.median(r[i] for r in found) for i in (0, 1))
                   for lever, found in runs.items()}
        rows.append((label, medians))
    print("| family | lever | train steps/s | ratio | scored candidates/s | ratio |")
    print("|---|---|---|---|---|---|")
    for label, medians in rows:
        plain = medians[False]
        for lever, (steps, scored) in medians.items():
            print(f"| {label} | {'channels_last' if lever else 'plain'} | {steps:.2f} | "
                  f"{steps / plain[0]:.2f} | {scored:,.0f} | {scored / plain[1]:.2f} |")


if __name__ == "__main__":
    main()
