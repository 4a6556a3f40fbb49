"""The throughput levers in the real training loop and scorer, side by side.

For the pixel ResNet (LfI, first frames) and the video CNN on 4 frames (GD,
clips), at the cpu preset: ``lfid.train.train`` for N steps on a small real
dataset, and ``ModelScorer.score`` on frames in memory, each plain and with
each lever of ``--levers`` (``channels_last``, ``compile``: torch.compile
with inductor's CPU backend, ``both``, ``deep_stem``: timm's deep stem in
place of the 64-wide 7x7 convolution, ``deep_stem_cl``: it in channels-last
order), in rounds within one process whose
order rotates, since a process's first runs are slower than its later ones;
each run's figures are printed, then the medians and their ratio to plain.
Training is reported twice: the run's recorded steps over its recorded
seconds (compile time included), and the steady rate of its logged windows
after the first (compile time excluded). Scoring with ``compile`` wraps the
scorer's model in torch.compile and warms it up on the same batch size first.
The datasets are built first from a few real tasks (the simulator venv is
needed), in FOLDER.

    python benchmarks/bench_levers.py FOLDER [--steps 200] [--candidates 2048] [--rounds 4]
        [--levers channels_last,compile,both,deep_stem,deep_stem_cl] [--only "pixel"]
        [--resolution 64] [--frames 4]
    python benchmarks/bench_levers.py FOLDER --scoring [--rounds 4]
    python benchmarks/bench_levers.py FOLDER --side-by-side [--workers 2] [--rounds 2]

``--scoring`` measures the scorer alone, on one channels-last run of each
family: its batch size (64, 256 = lfid's, 1,024) and torch.inference_mode in
place of no_grad, in rotating rounds.

``--side-by-side`` measures the cores' split instead: a pair of trainings
(the demo's: deep stem, channels last) one after the other on all threads,
against the same pair in two processes side by side on a thread each (the
``processes`` executor's way), wall time of the pair, the processes' start
included.

Run it alone: another process on the cores lowers every figure.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from lfid.data.build import DataConfig, build_dataset
from lfid.data.cache import StatusCache, build_status_cache
from lfid.errors import run_script
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold
from lfid.train import TrainConfig, train

# (label, family, model options, input, frames)
def families(frames: int) -> tuple:
    return (("pixel ResNet (LfI)", "pixel-resnet", {}, "image", 1),
            (f"video CNN, {frames} frames (GD)", "video-resnet", {"num_frames": frames}, "clip",
             frames))


def datasets(folder: Path, resolution: int = 64, frames: int = 4) -> dict:
    """A first-frame and a clip dataset of 8 training tasks."""
    fold = get_fold("ball_within_template", 0)
    tasks = tuple(sorted(next(t for t in fold.train if t.startswith(f"{p:05d}"))
                         for p in range(8)))
    out = {}
    with SimulatorPool() as pool:
        cache = StatusCache(folder / "status", 500, create=True,
                            phyre_version=pool.versions()["phyre"])
        build_status_cache(cache, tasks, pool, progress=False)
        for kind, length in (("image", 1), ("clip", frames)):
            config = DataConfig(split="train", tasks=tasks, num_actions=500, positives=32,
                                negatives=32, resolution=resolution, frames=length)
            where = folder / f"{kind}-{resolution}px-{length}"
            if not (where / "manifest.json").exists():
                build_dataset(config, where, cache, pool, progress=False)
            out[kind] = where
    return out


# Each lever as the TrainConfig fields it sets ("stem": the model's).
LEVERS = {"plain": {}, "channels_last": {"channels_last": True}, "compile": {"compile": True},
          "both": {"channels_last": True, "compile": True}, "deep_stem": {"stem": "deep"},
          "deep_stem_cl": {"stem": "deep", "channels_last": True}}


def training_rates(config: TrainConfig, run: Path) -> tuple:
    """(recorded steps/s, steady steps/s) of one fresh run: its steps over its
    recorded seconds, and the median rate of its logged windows after the
    first (where compilation happens)."""
    summary = train(config, run, resume="never", progress=False)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    windows = [r["samples_per_s"] / config.batch_size for r in rows
               if r.get("split") == "train" and "samples_per_s" in r][1:]
    return summary["steps"] / summary["seconds"], statistics.median(windows)


def scoring_rate(scorer: ModelScorer, frames: np.ndarray, repeats: int = 2) -> float:
    """Candidates/s of ``scorer.score`` on uint8 frames (N, T, R, R) in memory."""
    inputs = type("Inputs", (), {"frames": frames[:, 0] if frames.shape[1] == 1 else
                                 list(frames)})()
    scorer.score(None, None, None, inputs)  # warm-up
    started = time.perf_counter()
    for _ in range(repeats):
        scorer.score(None, None, None, inputs)
    return repeats * len(frames) / (time.perf_counter() - started)


# Scoring levers: (label, batch size, inference_mode)
SCORING = (("batch 256, no_grad (lfid's)", 256, False), ("batch 64", 64, False),
           ("batch 1,024", 1024, False), ("batch 256, inference_mode", 256, True))


def scoring_levers(args, data: dict, rng) -> None:
    """Candidates/s of one trained channels-last run per family under each
    of ``SCORING``, in rounds whose order rotates; medians and ratios."""
    rows = []
    for label, family, options, kind, frames in families(args.frames):
        if args.only not in label:
            continue
        run = args.folder / f"run-{family}-channels_last-scoring-{args.resolution}px"
        if not (run / "summary.json").exists():
            train(TrainConfig(train_data=str(data[kind]), model=family,
                              model_config={"preset": "cpu", **options,
                                            "image_size": args.resolution}, input=kind,
                              num_frames=frames, max_steps=20, batch_size=32,
                              channels_last=True), run, resume="never", progress=False)
        side = args.resolution
        clips = rng.integers(0, 7, (args.candidates, frames, side, side)).astype(np.uint8)
        rates = {lever[0]: [] for lever in SCORING}
        for number in range(args.rounds):
            shift = number % len(SCORING)
            for name, batch, inference in SCORING[shift:] + SCORING[:shift]:
                scorer = ModelScorer(run, batch_size=batch)
                with torch.inference_mode(inference):
                    rates[name].append(scoring_rate(scorer, clips))
                print(f"  {label}, round {number}, {name}: {rates[name][-1]:,.0f} candidates/s",
                      flush=True)
        rows.append((label, {name: statistics.median(found) for name, found in rates.items()}))
    print("| family | scoring | candidates/s | ratio |")
    print("|---|---|---|---|")
    for label, medians in rows:
        base = medians[SCORING[0][0]]
        for name, rate in medians.items():
            print(f"| {label} | {name} | {rate:,.0f} | {rate / base:.2f} |")


def _train_on(threads: int, config: TrainConfig, run: Path) -> tuple:
    """training_rates on ``threads`` torch threads (in a worker process)."""
    torch.set_num_threads(threads)
    return training_rates(config, run)


def side_by_side(args, data: dict) -> None:
    """Wall seconds of two trainings one after the other on all threads
    against two side by side in ``args.workers`` processes on
    threads // workers threads each, in rounds whose order alternates."""
    threads = torch.get_num_threads()
    print(f"{threads} threads; {args.workers} processes side by side on "
          f"{threads // args.workers} each; {args.steps} steps a run, "
          f"{args.resolution} px, deep stem, channels last")
    for label, family, options, kind, frames in families(args.frames):
        if args.only not in label:
            continue
        config = TrainConfig(train_data=str(data[kind]), model=family,
                             model_config={"preset": "cpu", **options, "stem": "deep",
                                           "image_size": args.resolution},
                             input=kind, num_frames=frames, max_steps=args.steps,
                             batch_size=32, log_every=25, checkpoint_every=10 * args.steps,
                             channels_last=True)
        walls = {"one after the other": [], "side by side": []}
        for number in range(args.rounds):
            order = list(walls) if number % 2 == 0 else list(walls)[::-1]
            for way in order:
                runs = [args.folder / f"pair-{family}-{number}-{way[:4]}-{k}"
                        for k in range(args.workers)]
                started = time.perf_counter()
                if way == "side by side":
                    context = multiprocessing.get_context("spawn")
                    with ProcessPoolExecutor(args.workers, mp_context=context) as workers:
                        list(workers.map(_train_on, [threads // args.workers] * args.workers,
                                         [config] * args.workers, runs))
                else:
                    for run in runs:
                        training_rates(config, run)
                walls[way].append(time.perf_counter() - started)
                print(f"  {label}, round {number}, {way}: {walls[way][-1]:.1f} s for "
                      f"{args.workers} runs", flush=True)
        serial, parallel = (statistics.median(walls[w]) for w in walls)
        print(f"| {label} | {serial:.1f} s | {parallel:.1f} s | {serial / parallel:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--candidates", type=int, default=2048)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--levers", default="channels_last",
                        help=f"comma-separated, of {', '.join(LEVERS)}; plain always runs")
    parser.add_argument("--only", default="", help="families whose label contains this")
    parser.add_argument("--resolution", type=int, default=64,
                        help="the frames' side in pixels (the demo's: 32)")
    parser.add_argument("--frames", type=int, default=4,
                        help="the video CNN's clip length (the demo's: 8)")
    parser.add_argument("--side-by-side", action="store_true",
                        help="a pair of trainings in parallel processes against in turn")
    parser.add_argument("--workers", type=int, default=2,
                        help="--side-by-side: processes (and runs a round)")
    parser.add_argument("--scoring", action="store_true",
                        help="the scorer's levers (batch size, inference_mode) instead")
    args = parser.parse_args()
    levers = ["plain"] + [name for name in args.levers.split(",") if name and name != "plain"]
    unknown = [name for name in levers if name not in LEVERS]
    if unknown:
        parser.error(f"unknown lever {unknown[0]!r}; the levers are {', '.join(LEVERS)}")
    data = datasets(args.folder, args.resolution, args.frames)
    rng = np.random.default_rng(0)
    if args.scoring:
        return scoring_levers(args, data, rng)
    if args.side_by_side:
        return side_by_side(args, data)
    print(f"{torch.get_num_threads()} threads; batch 32 (cpu recipe); {args.rounds} rounds, the "
          f"order alternating; medians, and their ratio to the plain one")
    rows = []
    for label, family, options, kind, frames in families(args.frames):
        if args.only not in label:
            continue
        runs = {lever: [] for lever in levers}
        for number in range(args.rounds):
            shift = number % len(levers)
            for lever in levers[shift:] + levers[:shift]:
                fields = LEVERS[lever]
                config = TrainConfig(train_data=str(data[kind]), model=family,
                                     model_config={"preset": "cpu", **options,
                                                   "image_size": args.resolution,
                                                   **({"stem": fields["stem"]}
                                                      if "stem" in fields else {})},
                                     input=kind,
                                     num_frames=frames, max_steps=args.steps, batch_size=32,
                                     log_every=25, checkpoint_every=10 * args.steps,
                                     channels_last=fields.get("channels_last", False),
                                     compile=fields.get("compile", False))
                run = args.folder / f"run-{family}-{lever}-{number}"
                recorded, steady = training_rates(config, run)
                side = args.resolution
                clips = rng.integers(0, 7, (args.candidates, frames, side, side)).astype(np.uint8)
                scorer = ModelScorer(run)
                if fields.get("compile"):
                    scorer.model = torch.compile(scorer.model, dynamic=False)
                scored = scoring_rate(scorer, clips)
                runs[lever].append((recorded, steady, scored))
                print(f"  {label}, round {number}, {lever}: {recorded:.2f} steps/s recorded, "
                      f"{steady:.2f} steady, {scored:,.0f} candidates/s", flush=True)
        medians = {lever: tuple(statistics.median(r[i] for r in found) for i in range(3))
                   for lever, found in runs.items()}
        rows.append((label, medians))
    print("| family | lever | train steps/s, recorded | ratio | steady | ratio "
          "| scored candidates/s | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for label, medians in rows:
        plain = medians["plain"]
        for lever, figures in medians.items():
            cells = " | ".join(f"{value:,.2f} | {value / base:.2f}"
                               for value, base in zip(figures, plain))
            print(f"| {label} | {lever} | {cells} |")

if __name__ == "__main__":
    sys.exit(run_script(main))
