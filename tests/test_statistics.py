"""Comparisons with intervals (lfid.statistics): the interval covers a known
difference at about its nominal rate, holds its 95 % under null simulations
fitted to an archived cell (or refuses a seed claim), agrees with scipy's
paired t interval where both apply, and refuses what would mislead: an
evaluation given twice, folds one side lacks, a record without its cell."""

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
        result = compare(_side("A", folds_a), _side("B", folds_b))
        covered += result.low <= 4 <= result.high
    assert 0.88 <= covered / trials <= 0.99, covered


def test_it_is_scipys_paired_t_interval_on_one_fold_and_seed():
    """One seed a side, one fold: the task term alone, which is the paired t
    interval of the per-task differences."""
    from scipy.stats import ttest_rel

    rng = np.random.default_rng(3)
    a = rng.uniform(0, 100, size=(1, 200))
    b = a - 5 + rng.normal(0, 20, size=(1, 200))
    ours = compare(_side("A", {0: a}), _side("B", {0: b}))
    theirs = ttest_rel(a[0], b[0]).confidence_interval(0.95)
    assert ours.difference == pytest.approx(float((a - b).mean()))
    assert (ours.low, ours.high) == (pytest.approx(theirs.low), pytest.approx(theirs.high))
    assert ours.covers == "tasks only" and not ours.distinguishable


def test_the_seed_term_is_the_two_way_anova_estimate():
    """A seed effect shared by a run's tasks: the interval widens by it, and
    the estimate recovers a known seed variance on many tasks."""
    from lfid.statistics import seed_variance

    rng = np.random.default_rng(4)
    effect = rng.normal(0, 3, size=(4000, 5, 1))
    credits = 40 + rng.normal(0, 10, size=(1, 1, 400)) + effect + rng.normal(0, 5, (4000, 5, 400))
    assert seed_variance(credits).mean() == pytest.approx(9.0, rel=0.05)
    assert seed_variance(np.ones((3, 50))) == 0.0


@pytest.mark.parametrize("d, low, high, words", [
    (2.0, 1.0, 3.0, "A above B by 2.00 [1.00, 3.00]"),
    (-2.0, -3.0, -1.0, "A below B by 2.00 [-3.00, -1.00]"),
    (2.0, -1.0, 5.0, "A and B are not distinguishable at this size: difference 2.00 [-1.00, 5.00]"),
])
def test_the_verdict_in_words(d, low, high, words):
    comparison = Comparison("A", "B", d, low, high, 0.95, 1, 50, (3, 3))
    assert comparison.verdict().startswith(words)
    assert comparison.verdict().endswith(
        "(50 tasks, 1 fold, 3 vs 3 seeds; 95 % over new seeds and new tasks of these templates)")
    tasks_only = Comparison("A", "B", d, low, high, 0.95, 1, 50, (3, 1), covers="tasks only")
    assert tasks_only.verdict() == (
        f"A minus B is {d:.2f} [{low:.2f}, {high:.2f}] on these seeds (50 tasks, 1 fold, 3 vs 1 "
        f"seeds; 1 seed: the interval covers tasks only, so no claim about seeds)")
    assert not tasks_only.distinguishable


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
    # One seed a side of a seeded scorer: a difference on these tasks, no claim about seeds.
    assert "seed 0 minus seed 1 is" in done.stdout and "covers tasks only" in done.stdout
    results = json.loads((folders[0] / "results.json").read_text())
    assert done.stdout.startswith(f"seed 0: AUCCESS {results['auccess']:.2f} (1 seed)")


# Slow (10,000 candidates on 500 tasks, 5 times): opt-in with `make test-slow`; the quick
# suite keeps RAND equal to PHYRE's RandomAgent (tests/test_evaluate.py) and two seeds of
# a shuffled order not distinguishable (above).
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
    result = compare(shuffled, load_side("RAND", [tmp_path / "rand"]))  # RAND has no seed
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


# -- calibration: null simulations fitted to an archived cell ----------------------------------

ARCHIVED_CELL = "results/exp2-cpu-cnn/record.json:gd-nf4"  # the video CNN on 4 frames, 3 seeds


def _fitted_truth():
    """(per-task mean credits (T,), per-task residual sd (T,), fitted seed sd)
    of the archived cell: what a null simulation draws around."""
    from pathlib import Path

    from lfid.statistics import seed_variance

    root = Path(__file__).resolve().parents[1]
    side = load_side("GD-4", [str(root / ARCHIVED_CELL)])
    credits = next(iter(side.credits.values()))  # (3, 50)
    residual = credits - credits.mean(axis=0) - credits.mean(axis=1, keepdims=True) + credits.mean()
    spread = np.sqrt((residual ** 2).sum(axis=0) / (credits.shape[0] - 1))
    return credits.mean(axis=0), spread, float(np.sqrt(seed_variance(credits)))


def _simulate(rng, trials, seeds, truth, seed_sd, shift=0.0):
    """float (trials, seeds, tasks): a side's credits under the fitted truth,
    a seed effect of sd ``seed_sd`` shared by each run's tasks, clipped to [0, 100]."""
    means, spread, _ = truth
    effect = rng.normal(0, seed_sd, size=(trials, seeds, 1))
    noise = rng.normal(0, 1, size=(trials, seeds, means.size)) * spread
    return np.clip(means + shift + effect + noise, 0, 100)


def _rejections(a, b, borrowed=None, deterministic_b=False):
    """Per trial: the interval excludes 0 (vectorised ``compare``)."""
    from lfid.statistics import fold_terms, t_interval

    one = (0.0, np.inf) if deterministic_b else borrowed
    difference, terms = fold_terms(a, b, a_seed=borrowed, b_seed=one)
    low, high, _ = t_interval(difference, terms)
    return (low > 0) | (high < 0)


@pytest.mark.parametrize("seed_sd", [0.0, 2.5])
@pytest.mark.parametrize("design", [(3, 3), (5, 5), (3, 1), (1, 1)])
def test_the_interval_holds_its_95_percent_under_the_null(design, seed_sd):
    """No true difference: both sides drawn from the same fitted truth. Where
    every side has 2+ seeds, or a one-seed side borrows the seed variance of
    a 3-seed cell of the same kind, 2-8 % of the intervals exclude 0; a
    one-seed side with nothing to borrow is refused a seed claim."""
    rng = np.random.default_rng(11 + int(10 * seed_sd) + 7 * design[1])
    truth, trials = _fitted_truth(), 2000
    a = _simulate(rng, trials, design[0], truth, seed_sd)
    b = _simulate(rng, trials, design[1], truth, seed_sd)
    borrowed = None
    if 1 in design:
        from lfid.statistics import seed_variance

        # Pooled from the record's two 3-seed cells of the family (4 degrees of freedom).
        lenders = [_simulate(rng, trials, 3, truth, seed_sd) for _ in range(2)]
        borrowed = (sum(seed_variance(x) for x in lenders) / 2, 4)
    rate = _rejections(a, b, borrowed).mean()
    assert 0.02 <= rate <= 0.08, (design, seed_sd, rate)
    if 1 in design:  # without a variance to borrow, the verdict claims nothing about seeds
        sides = [Side(n, {("ball_within_template", 0, "test"): x[0]},
                      {("ball_within_template", 0, "test"): tuple(f"t{i}" for i in range(50))})
                 for n, x in (("A", a), ("B", b))]
        result = compare(*sides)
        assert result.covers == "tasks only" and not result.distinguishable
        assert "covers tasks only, so no claim about seeds" in result.verdict()


def test_a_seedless_baseline_needs_no_borrowed_variance():
    """RAND against a 3-seed model: RAND's seed term is 0, known, not missing,
    so the verdict covers seeds; the same one-seed side from a seeded scorer
    covers tasks only. Under the null the rate stays within 8 %."""
    rng = np.random.default_rng(5)
    truth = _fitted_truth()
    a = _simulate(rng, 2000, 3, truth, 2.5)
    b = np.broadcast_to(_simulate(rng, 1, 1, truth, 0.0), (2000, 1, 50))
    assert _rejections(a, b, deterministic_b=True).mean() <= 0.08
    key = ("ball_within_template", 0, "test")
    tasks = {key: tuple(f"t{i}" for i in range(50))}
    model = Side("model", {key: a[0]}, tasks)
    for deterministic, covers in ((True, "seeds and tasks"), (False, "tasks only")):
        rand = Side("RAND", {key: b[0]}, tasks, deterministic=deterministic)
        assert compare(model, rand).covers == covers


def test_the_smallest_difference_three_seeds_a_side_detect_80_percent_of_the_time():
    """The power figure docs/statistics.md gives: 3 vs 3 seeds on the 50 tasks
    of the fitted truth, its seed spread included."""
    rng = np.random.default_rng(2)
    truth = _fitted_truth()
    detected = {}
    for shift in (4.0, 6.0, 8.0, 10.0):
        a = _simulate(rng, 1000, 3, truth, truth[2], shift)
        b = _simulate(rng, 1000, 3, truth, truth[2])
        detected[shift] = _rejections(a, b).mean()
    assert detected[4.0] < 0.8 <= detected[10.0], detected
    print("power at 3 vs 3 seeds, 50 tasks:", detected)


def _results(tasks, solved_at, scorer="vit:run", fold=0):
    return {"eval_setup": "ball_within_template", "fold": fold, "split": "test",
            "candidates": 100, "scorer": {"name": scorer},
            "tasks": {t: {"attempts": a, "solved": a > 0} for t, a in zip(tasks, solved_at)}}


def test_what_would_mislead_is_refused_or_said(tmp_path):
    """An evaluation given twice, folds one side lacks, a path that does not
    exist, a record given without its cell, borrowing too little."""
    from lfid.cli import main
    from lfid.errors import LfidError
    from lfid.statistics import side_from_results, summary_lines

    tasks = [f"0000{i}:00{j}" for i in range(5) for j in range(2)]
    one = _results(tasks, [1, 0, 2, 0, 3, 0, 1, 1, 0, 4])
    with pytest.raises(LfidError, match="is the same evaluation as evaluation 1, so it would "
                                        "count as a second seed"):
        side_from_results("A", [one, json.loads(json.dumps(one))])
    (tmp_path / "a.json").write_text(json.dumps(one))
    with pytest.raises(LfidError, match="an evaluation is given twice"):
        load_side("A", [tmp_path / "a.json", tmp_path / "a.json"])
    with pytest.raises(LfidError, match="does not exist"):
        load_side("A", [tmp_path / "missing"])
    record = tmp_path / "rec"
    record.mkdir()
    import shutil
    from pathlib import Path

    shutil.copy(Path(__file__).resolve().parents[1] / "results" / "demo-cpu-cnn" / "record.json",
                record / "record.json")
    with pytest.raises(LfidError, match="name one of its cells as .*record.json:CELL, one of: "
                                        "random, vit, gd-nf4"):
        load_side("A", [record])
    # Folds one side lacks are named, and the summary is on the shared ones.
    a = side_from_results("A", [one, _results(tasks, [0] * 10, fold=1)])
    b = side_from_results("B", [_results(tasks, [2] * 10, scorer="random")])
    result = compare(a, b)
    assert result.dropped == (("ball_within_template", 1, "test"),) and result.folds == 1
    lines = summary_lines((a, b), result)
    assert lines[0] == f"A: AUCCESS {a.on([('ball_within_template', 0, 'test')]).auccess():.2f} (1 seed)"
    assert lines[2] == "(left out, run by one side only: ball_within_template fold 1 (test))"
    with pytest.raises(LfidError, match="share no evaluated fold .A ran ball_within_template "
                                        "fold 1 .test.; B ran ball_within_template fold 0"):
        compare(side_from_results("A", [_results(tasks, [0] * 10, fold=1)]), b)
    with pytest.raises(LfidError, match="give 0 degrees of freedom; borrow from at least 4"):
        compare(a, b, borrow=[b])
    # One run on both sides (a cell two records share) is refused unless the seeds are paired.
    c = side_from_results("C", [one, _results(tasks, [5] * 10, scorer="vit:other")])
    with pytest.raises(LfidError, match="share an evaluation"):
        compare(a, c)
    # The CLI says the bootstrap's flags are gone and still answers.
    (tmp_path / "b.json").write_text(json.dumps(_results(tasks, [2] * 10, scorer="random")))
    code = main(["compare", str(tmp_path / "a.json"), "--against", str(tmp_path / "b.json"),
                 "--resamples", "10"])
    assert code == 0


def test_paired_seeds_and_templates_as_the_unit():
    """Seed i of a lever and of its baseline share the data order: paired, the
    shared seed effect cancels. Clustered, the verdict is about new templates."""
    rng = np.random.default_rng(9)
    shared = rng.normal(0, 6, size=(3, 1))
    base = 30 + rng.normal(0, 15, size=(1, 50))
    a = {0: base + shared + 1 + rng.normal(0, 1, size=(3, 50))}
    b = {0: base + shared + rng.normal(0, 1, size=(3, 50))}
    apart, paired = compare(_side("A", a), _side("B", b)), compare(_side("A", a), _side("B", b),
                                                                   pair_seeds=True)
    assert paired.high - paired.low < (apart.high - apart.low) / 3
    assert paired.distinguishable and "3 vs 3 seeds, paired" in paired.verdict()
    tasks = tuple(f"{i // 2:05d}:{i % 2:03d}" for i in range(50))
    key = ("ball_within_template", 0, "test")
    side_a = Side("A", {key: a[0]}, {key: tasks})
    side_b = Side("B", {key: b[0]}, {key: tasks})
    clustered = compare(side_a, side_b, clustered=True, pair_seeds=True)
    assert clustered.verdict().endswith("95 % over new seeds and new templates)")
    # 25 templates are fewer units than 50 tasks.
    assert clustered.df < compare(side_a, side_b, pair_seeds=True).df


def test_a_side_keeps_one_setup_of_a_record_that_ran_several():
    """``lfid compare --setup``: the archived small miniature ran its cells
    within and across templates; a side of one setup keeps that setup's
    evaluations (3 seeds of fold 0), and a setup it did not run is one sentence."""
    from pathlib import Path

    from lfid.errors import LfidError

    root = Path(__file__).resolve().parents[1]
    spec = str(root / "results/mini32-cpu-cnn/record.json:gd-nf4")
    both = load_side("GD-4", [spec])
    cross = load_side("GD-4", [spec], "ball_cross_template")
    assert {key[0] for key in both.credits} >= {"ball_within_template", "ball_cross_template"}
    assert list(cross.credits) == [("ball_cross_template", 0, "test")]
    assert cross.credits[("ball_cross_template", 0, "test")].shape == (3, 50)
    assert list(load_side("GD-4", [spec], "ball_cross_template", 0).credits) == list(cross.credits)
    with pytest.raises(LfidError, match="none of its evaluations is of eval setup "
                                        "two_balls_within_template"):
        load_side("GD-4", [spec], "two_balls_within_template")
    with pytest.raises(LfidError, match="none of its evaluations is of fold 7"):
        load_side("GD-4", [spec], fold=7)
