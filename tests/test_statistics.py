"""Comparisons with intervals (lfid.statistics): the bootstrap covers a
known difference at about its nominal rate, agrees with scipy's where both
apply, and two seeds of one random agent come out not distinguishable."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from lfid.evaluate import EvalConfig, RandomScorer, ShuffledRandomScorer, evaluate
from lfid.statistics import Comparison, Side, compare, load_side


def _side(label, credits_by_fold):
    credits = {("ball_within_template", f, "test"): np.asarray(c, float)
               for f, c in credits_by_fold.items()}
    tasks = {k: tuple(f"t{i}" for i in range(v.shape[1])) for k, v in credits.items()}
    return Side(label, credits, tasks)


def test_a_known_difference_is_covered_at_about_the_nominal_rate():
    """Synthetic tasks of varied difficulty, two folds, 8 seeds a side.
    A's gain over B differs from task to task (4 points in expectation) and
    each seed shifts a side as a whole, so both the tasks drawn and the
    seeds trained move the difference; the 95 % interval should hold the
    4 in about 95 of 100 trials."""
    rng = np.random.default_rng(7)
    trials, covered = 120, 0
    for _ in range(trials):
        folds_a, folds_b = {}, {}
        for fold in (0, 1):
            difficulty = rng.uniform(0, 60, size=80)
            gain = rng.normal(4, 20, size=80)
            seed_a, seed_b = rng.normal(0, 6, size=(8, 1)), rng.normal(0, 6, size=(8, 1))
            folds_a[fold] = difficulty + gain + seed_a + rng.normal(0, 3, size=(8, 80))
            folds_b[fold] = difficulty + seed_b + rng.normal(0, 3, size=(8, 80))
        result = compare(_side("A", folds_a), _side("B", folds_b), resamples=1000,
                         seed=int(rng.integers(1 << 30)))
        covered += result.low <= 4 <= result.high
    assert 0.88 <= covered / trials <= 0.99, covered


def test_it_agrees_with_scipys_paired_bootstrap_on_one_fold_and_seed():
    from scipy.stats import bootstrap

    rng = np.random.default_rng(3)
    a = rng.uniform(0, 100, size=(1, 200))
    b = a - 5 + rng.normal(0, 20, size=(1, 200))
    ours = compare(_side("A", {0: a}), _side("B", {0: b}), resamples=8000)
    theirs = bootstrap((a[0], b[0]), lambda x, y, axis: x.mean(axis) - y.mean(axis),
                       paired=True, vectorized=True, n_resamples=8000, method="percentile",
                       random_state=0).confidence_interval
    assert ours.difference == pytest.approx(5.0 + (a - b - 5).mean())
    assert ours.low == pytest.approx(theirs.low, abs=0.3)
    assert ours.high == pytest.approx(theirs.high, abs=0.3)


@pytest.mark.parametrize("d, low, high, words", [
    (2.0, 1.0, 3.0, "A above B by 2.00 [1.00, 3.00]"),
    (-2.0, -3.0, -1.0, "A below B by 2.00 [-3.00, -1.00]"),
    (2.0, -1.0, 5.0, "A and B are not distinguishable at this size: difference 2.00 [-1.00, 5.00]"),
])
def test_the_verdict_in_words(d, low, high, words):
    comparison = Comparison("A", "B", d, low, high, 0.95, 1, 50, (3, 1))
    assert comparison.verdict().startswith(words)
    assert comparison.verdict().endswith("(50 tasks, 1 fold, 3 vs 1 seeds)")


def test_two_seeds_of_one_random_agent_are_not_distinguishable(pool, fold0, tmp_path):
    tasks = tuple(fold0.test[::10])  # 50 test tasks over the templates
    config = EvalConfig(candidates=500, tasks=tasks)
    folders = []
    for seed in (0, 1):
        folders.append(tmp_path / f"seed{seed}")
        evaluate(ShuffledRandomScorer(seed=seed), config, pool, folders[-1], progress=False)
    result = compare(load_side("seed 0", folders[:1]), load_side("seed 1", folders[1:]))
    assert not result.distinguishable, result.verdict()
    done = subprocess.run([sys.executable, "-m", "lfid.cli", "compare", str(folders[0]),
                           "--against", str(folders[1]), "--name", "seed 0",
                           "--against-name", "seed 1"], capture_output=True, text=True,
                          check=True)
    assert "seed 0 and seed 1 are not distinguishable at this size" in done.stdout
    results = json.loads((folders[0] / "results.json").read_text())
    assert done.stdout.startswith(f"seed 0: AUCCESS {results['auccess']:.2f} (1 seed)")


@pytest.mark.slow
def test_phyre_random_agent_is_below_a_shuffled_one_on_average_on_a_full_fold(pool, fold0, phyre_direct,
                                                                   tmp_path):
    """RAND (one fixed order for every task) against a fresh order per task, on
    all 500 test tasks of within fold 0: the direction from phyre alone, then
    lfid's verdict over the same tasks."""
    seeds = (0, 1, 2, 3)
    truth = phyre_direct(random_agents={"setup": "ball_within_template", "fold": 0,
                                        "count": 10000, "seeds": [0, 1]})["random_agents"]
    assert truth[1:].mean() > truth[0], truth  # measured with phyre alone: shuffled higher
    config = EvalConfig(candidates=10000, tasks=tuple(fold0.test))
    evaluate(RandomScorer(), config, pool, tmp_path / "rand", progress=False)
    for seed in seeds:
        evaluate(ShuffledRandomScorer(seed=seed), config, pool, tmp_path / f"s{seed}",
                 progress=False)
    shuffled = load_side("shuffled", [tmp_path / f"s{seed}" for seed in seeds])
    result = compare(shuffled, load_side("RAND", [tmp_path / "rand"]))
    print(f"phyre alone: RAND {100 * truth[0]:.2f}, shuffled seeds 0, 1: "
          f"{100 * truth[1]:.2f}, {100 * truth[2]:.2f}; lfid: {result.verdict()}")
    rand = json.loads((tmp_path / "rand" / "results.json").read_text())["auccess"]
    assert rand == pytest.approx(100 * truth[0], abs=0.01)  # the same agent as phyre's
    # lfid agrees with phyre on the direction. On this one fold the difference is within the
    # noise: measured 1.52 [-0.16, 3.16] (phyre alone: RAND 13.44, seeds 0 and 1 16.38 and
    # 14.94), so distinguishing the two agents takes more folds than one.
    assert result.difference > 0 and result.high > 0, result.verdict()


def test_sides_of_other_tasks_are_refused(tmp_path):
    from lfid.errors import LfidError

    a = _side("A", {0: np.zeros((1, 5))})
    b = Side("B", {k: np.zeros((1, 5)) for k in a.credits},
             {k: tuple(f"u{i}" for i in range(5)) for k in a.credits})
    with pytest.raises(LfidError, match="different tasks"):
        compare(a, b)
