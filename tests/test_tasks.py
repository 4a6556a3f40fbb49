"""Folds, their cache, task ids and templates."""

from __future__ import annotations

import json

import pytest

from lfid.errors import LfidError
from lfid.phyre_b import ball_task_ids
from lfid.tasks import EVAL_SETUPS, all_task_ids, get_fold, group_by_template, template_of


@pytest.mark.parametrize("eval_setup", EVAL_SETUPS)
def test_fold_cache_equals_phyre(pool, phyre_direct, tmp_path, monkeypatch, eval_setup):
    fold = get_fold(eval_setup, 0, tmp_path, pool)
    truth = phyre_direct(folds=[[eval_setup, 0]])
    for split in ("train", "dev", "test"):
        assert getattr(fold, split) == tuple(truth[f"fold:{eval_setup}:0:{split}"].tolist())
    assert (len(fold.train), len(fold.dev), len(fold.test)) == (1600, 400, 500)
    # The packaged task ids (what the pool validates against) are phyre's.
    assert ball_task_ids() == tuple(sorted(fold.train + fold.dev + fold.test))
    cached = json.loads((tmp_path / "folds" / f"{eval_setup}-0.json").read_text())
    assert cached["test"] == list(fold.test)
    # A second read comes from the JSON file: no simulator is reachable now.
    monkeypatch.setenv("LFID_SIM_VENV", str(tmp_path / "no-such-venv"))
    assert get_fold(eval_setup, 0, tmp_path) == fold


def test_cross_template_fold0_tests_known_templates(pool, cache_dir):
    fold = get_fold("ball_cross_template", 0, cache_dir, pool)
    assert sorted(group_by_template(fold.test)) == ["00003", "00004", "00014", "00015", "00019"]
    assert not set(map(template_of, fold.test)) & set(map(template_of, fold.train_and_dev))


def test_all_task_ids(pool, cache_dir):
    ids = all_task_ids(cache_dir, pool)
    groups = group_by_template(ids)
    assert len(ids) == 2500 and len(groups) == 25
    assert all(len(g) == 100 for g in groups.values())
    assert template_of("00012:345") == "00012"


@pytest.mark.parametrize("setup, fold, message", [
    ("ball_sideways", 0, "Unknown eval setup"),
    ("ball_within_template", 10, "Fold must be an integer"),
    ("ball_within_template", "0", "Fold must be an integer"),
])
def test_bad_fold_arguments(tmp_path, setup, fold, message):
    with pytest.raises(LfidError, match=message):
        get_fold(setup, fold, tmp_path)
