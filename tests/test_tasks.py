"""Folds (shipped with the package), task ids and templates."""

from __future__ import annotations

import pytest

from lfid.errors import LfidError
from lfid.phyre_b import ball_task_ids
from lfid.tasks import (EVAL_SETUPS, FOLDS, get_fold, group_by_template, task_ids_of, template_of,
                        tier_of_setup)


def _pinned_to_phyre(phyre_direct, pairs):
    truth = phyre_direct(folds=[list(p) for p in pairs])
    for eval_setup, fold_id in pairs:
        fold = get_fold(eval_setup, fold_id)
        for split in ("train", "dev", "test"):
            assert getattr(fold, split) == tuple(
                truth[f"fold:{eval_setup}:{fold_id}:{split}"].tolist()), (eval_setup, fold_id, split)
        assert (len(fold.train), len(fold.dev), len(fold.test)) == (1600, 400, 500)
        # The packaged task ids of the tier (what the pool validates against) are phyre's.
        assert task_ids_of(tier_of_setup(eval_setup)) == tuple(sorted(fold.train + fold.dev
                                                                      + fold.test))


def test_shipped_folds_equal_phyre(phyre_direct, monkeypatch):
    """A within-template fold of the ball tier and a cross-template one of the
    two-ball tier, read with no simulator reachable (phyre takes about 7 s a
    fold; the slow test pins all forty)."""
    monkeypatch.setenv("LFID_SIM_VENV", "/no-such-venv")
    _pinned_to_phyre(phyre_direct, [("ball_within_template", 0), ("two_balls_cross_template", 9)])


# Slow (about 7 s a fold): opt-in with `make test-slow`; the quick suite pins two folds,
# one of each tier (above), and the fold files' shape and counts (tests/test_tasks.py).
@pytest.mark.slow
def test_all_forty_shipped_folds_equal_phyre(phyre_direct):
    _pinned_to_phyre(phyre_direct, [(s, f) for s in EVAL_SETUPS for f in FOLDS])


def test_folds_partition_the_tasks_and_differ():
    tests = set()
    for eval_setup in EVAL_SETUPS:
        for fold_id in FOLDS:
            fold = get_fold(eval_setup, fold_id)
            assert not set(fold.train) & set(fold.dev) and not set(fold.dev) & set(fold.test)
            tests.add(fold.test)
    assert len(tests) == 40, "every fold has its own test split"


def test_cross_template_fold0_tests_known_templates():
    fold = get_fold("ball_cross_template", 0)
    assert sorted(group_by_template(fold.test)) == ["00003", "00004", "00014", "00015", "00019"]
    assert not set(map(template_of, fold.test)) & set(map(template_of, fold.train_and_dev))


def test_all_task_ids():
    ids = ball_task_ids()
    groups = group_by_template(ids)
    assert len(ids) == 2500 and len(groups) == 25
    assert all(len(g) == 100 for g in groups.values())
    assert template_of("00012:345") == "00012"


@pytest.mark.parametrize("setup, fold, message", [
    ("ball_sideways", 0, "Unknown eval setup"),
    ("ball_within_template", 10, "Fold must be an integer"),
    ("ball_within_template", "0", "Fold must be an integer"),
])
def test_bad_fold_arguments(setup, fold, message):
    with pytest.raises(LfidError, match=message):
        get_fold(setup, fold)
