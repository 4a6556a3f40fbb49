"""The calibration table and power figure of lfid's comparison intervals
(docs/statistics.md): null simulations fitted to an archived cell, the false
positives at "95 %" per design and seed-effect size, and the smallest
difference 3 vs 3 seeds detect 80 % of the time on its 50 tasks.

    python benchmarks/calibrate_intervals.py [--trials 4000]

The fitted truth: the video CNN on 4 frames, within fold 0, 3 seeds
(results/exp2-cpu-cnn, cell gd-nf4): its per-task mean credits, its per-task
residual spread, and a seed effect shared by each run's tasks (sd 0, the
fitted one, and 2.5). The same simulation runs, smaller, in
tests/test_statistics.py.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import sys

from lfid.errors import run_script
from lfid.statistics import fold_terms, load_side, seed_variance, t_interval

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "results" / "exp2-cpu-cnn" / "record.json"


def fitted_truth():
    credits = next(iter(load_side("GD-4", [f"{CELL}:gd-nf4"]).credits.values()))
    residual = credits - credits.mean(0) - credits.mean(1, keepdims=True) + credits.mean()
    spread = np.sqrt((residual ** 2).sum(0) / (credits.shape[0] - 1))
    return credits.mean(0), spread, float(np.sqrt(seed_variance(credits)))


def simulate(rng, truth, trials, seeds, seed_sd, shift=0.0):
    means, spread, _ = truth
    return np.clip(means + shift + rng.normal(0, seed_sd, (trials, seeds, 1))
                   + rng.normal(0, 1, (trials, seeds, means.size)) * spread, 0, 100)


def rejections(a, b, borrowed=None):
    difference, terms = fold_terms(a, b, a_seed=borrowed, b_seed=borrowed)
    low, high, _ = t_interval(difference, terms)
    return ((low > 0) | (high < 0)), high - low


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=4000)
    args = parser.parse_args()
    truth = fitted_truth()
    rng = np.random.default_rng(0)
    print(f"fitted: {truth[0].size} tasks, mean credit {truth[0].mean():.2f}, seed sd "
          f"{truth[2]:.2f}; {args.trials} trials a row")
    print("| seeds, A vs B | seed sd | false positives | mean width | one-seed side |")
    print("|---|---|---|---|---|")
    for seed_sd in (0.0, truth[2], 2.5):
        for design in ((3, 3), (5, 5), (3, 1), (1, 1)):
            a = simulate(rng, truth, args.trials, design[0], seed_sd)
            b = simulate(rng, truth, args.trials, design[1], seed_sd)
            note, borrowed = "–", None
            if 1 in design:  # pooled from two 3-seed cells of the family: 4 df
                lenders = [simulate(rng, truth, args.trials, 3, seed_sd) for _ in range(2)]
                borrowed = (sum(seed_variance(x) for x in lenders) / 2, 4)
                note = "borrows from two 3-seed cells (4 df)"
            rejected, width = rejections(a, b, borrowed)
            print(f"| {design[0]} vs {design[1]} | {seed_sd:.2f} | {100 * rejected.mean():.1f} % "
                  f"| {width.mean():.2f} | {note} |")
    print("\npower, 3 vs 3 seeds, the fitted seed sd:")
    for shift in np.arange(6.0, 11.0, 0.5):
        a = simulate(rng, truth, args.trials, 3, truth[2], shift)
        b = simulate(rng, truth, args.trials, 3, truth[2])
        print(f"  difference {shift:.1f}: detected {100 * rejections(a, b)[0].mean():.1f} %")


if __name__ == "__main__":
    sys.exit(run_script(main))
