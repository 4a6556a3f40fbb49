"""PHYRE-2B, the two-ball tier: its task ids and folds, its standard 6-d action
list, its statuses and first frames, its status cache, RAND and MEM, each
against plain phyre (``phyre_direct``) on a few tasks."""

from __future__ import annotations

from lfid.experiment.options import ExperimentOptions

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from lfid.data.cache import StatusCache, build_status_cache
from lfid.errors import LfidError, SimulatorError
from lfid.evaluate import EvalConfig, MemorizeScorer, RandomScorer, evaluate, rank_candidates
from lfid.tasks import (TWO_BALLS, get_fold, group_by_template, standard_actions, task_ids_of,
                        tier_of, tier_of_setup)
from replay import walk

SETUP = "two_balls_within_template"


@pytest.fixture(scope="module")
def fold2b():
    return get_fold(SETUP, 0)


@pytest.fixture(scope="module")
def tasks2b(fold2b):
    """The first test task of four templates spread over the 25."""
    by_template = group_by_template(fold2b.test)
    return [by_template[t][0] for t in ("00100", "00106", "00113", "00121")]


def test_the_tier_follows_the_template_and_the_setup(fold2b):
    assert tier_of("00100:000") == tier_of("00124:299") == TWO_BALLS
    assert tier_of("00024:099") == "ball"
    assert tier_of_setup("two_balls_cross_template") == TWO_BALLS
    assert {tier_of(t) for t in fold2b.train + fold2b.dev + fold2b.test} == {TWO_BALLS}
    assert (len(fold2b.train), len(fold2b.dev), len(fold2b.test)) == (1600, 400, 500)
    assert len(task_ids_of(TWO_BALLS)) == 2500
    assert sorted(group_by_template(task_ids_of(TWO_BALLS))) == [f"{100 + i:05d}" for i in range(25)]


def test_the_two_ball_action_list_is_phyres(pool):
    ours = standard_actions(3000, tier=TWO_BALLS)
    assert ours.shape == (3000, 6) and ours.dtype == np.float32
    np.testing.assert_array_equal(ours, pool.phyre_standard_actions(3000, tier=TWO_BALLS))
    # The ball tier's list is the same as before tiers.
    np.testing.assert_array_equal(standard_actions(500), pool.phyre_standard_actions(500))


def test_two_ball_statuses_and_frames_equal_direct_phyre(pool, phyre_direct, tmp_path, tasks2b):
    cache = StatusCache(tmp_path, 300, create=True, tier=TWO_BALLS)
    assert cache.folder == tmp_path / "two_balls" / "actions-300"
    build_status_cache(cache, tasks2b, pool, progress=False, use_official=False)
    statuses = cache.matrix(tasks2b)
    assert {-1, 0, 1} <= set(np.unique(statuses)), "solved, unsolved and invalid actions all seen"
    actions = standard_actions(300, tier=TWO_BALLS)
    # Per task its first solving action and a few others, valid or not.
    rows, cols = [], []
    for row, line in enumerate(statuses):
        picks = list(np.flatnonzero(line == 1)[:1]) + list(range(4))
        rows += [row] * len(picks)
        cols += picks
    task_ids = [tasks2b[r] for r in rows]
    truth = phyre_direct(tier=TWO_BALLS, task_ids=task_ids, actions=actions[cols].tolist())
    np.testing.assert_array_equal(statuses[rows, cols], truth["statuses"])
    # The first frame, both red balls drawn in, as phyre renders it.
    ours = pool.first_frames(task_ids, actions[cols])
    starts = np.concatenate([[0], np.cumsum(truth["lengths"])[:-1]])
    valid = truth["lengths"] > 0
    np.testing.assert_array_equal(ours.valid, valid)
    np.testing.assert_array_equal(ours.frames[valid], truth["frames"][starts[valid]])


def test_tiers_are_not_mixed(pool, tasks2b, tmp_path):
    with pytest.raises(SimulatorError, match=r"two_balls-tier tasks must have shape \(N, 6\)"):
        pool.statuses(tasks2b[:1], standard_actions(1))
    with pytest.raises(SimulatorError, match="mix the ball and two_balls tiers"):
        pool.statuses([tasks2b[0], "00000:001"], standard_actions(2, tier=TWO_BALLS))
    with pytest.raises(LfidError, match="of the two_balls tier, not this ball-tier status cache"):
        StatusCache(tmp_path, 10, create=True).has(tasks2b[0])


def test_rand_on_two_ball_tasks_is_phyres_random_agent(pool, phyre_direct, tmp_path, fold2b):
    """RAND walks the two-ball standard list in order; PHYRE's own
    RandomAgent and Evaluator on the same tasks give the same AUCCESS."""
    tasks = [ids[0] for ids in group_by_template(fold2b.test).values()][::3]  # 9 templates
    config = EvalConfig(eval_setup=SETUP, candidates=1000, tasks=tuple(tasks))
    results = evaluate(RandomScorer(), config, pool, tmp_path, progress=False)
    truth = phyre_direct(random_agents={"setup": SETUP, "fold": 0, "count": 1000, "seeds": [],
                                        "task_ids": tasks})["random_agents"][0]
    assert results["num_tasks"] == len(tasks)
    assert results["auccess"] == pytest.approx(100 * truth, abs=1e-9)
    assert 0 < results["auccess"] < 100, "some tasks solved, not all at once"


def test_mem_learns_two_ball_templates_from_a_cache_the_command_line_built(sim_venv, pool,
                                                                           tmp_path, fold2b):
    """``lfid cache build`` on training tasks of the tier, then MEM from that
    cache through the protocol, replayed by hand against the truth."""
    templates = ("00100", "00104", "00111")
    env = dict(os.environ, LFID_SIM_VENV=str(sim_venv), LFID_HOME=str(tmp_path / "home"))
    status = tmp_path / "status"
    built = subprocess.run([sys.executable, "-m", "lfid.cli", "cache", "build", "--eval-setup",
                            SETUP, "--split", "train", "--templates", ",".join(templates),
                            "--tasks-per-template", "8", "--actions", "200", "--no-official",
                            "--quiet", "--workers", "2", "--out", str(status)],
                           env=env, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-2000:]
    cache = StatusCache(status, 200, tier=TWO_BALLS)
    train = cache.task_ids()
    assert len(train) == 24 and set(train) <= set(fold2b.train)
    test = [t for t in fold2b.test if t[:5] in templates][::10]
    scorer = MemorizeScorer.from_cache(cache, train, test, "24 training tasks")
    assert scorer.source["template_aware"]
    results = evaluate(scorer, EvalConfig(eval_setup=SETUP, candidates=200, tasks=tuple(test)),
                       pool, tmp_path / "mem", progress=False)
    actions = standard_actions(200, tier=TWO_BALLS)
    for task_id in test:
        order = rank_candidates(scorer.score([task_id] * 200, np.arange(200), None, None))
        truth = pool.statuses([task_id] * 200, actions)
        assert (results["tasks"][task_id]["attempts"], results["tasks"][task_id]["solved"]) == \
            walk(truth[order])


def test_a_two_ball_sample_decodes_to_the_frame_phyre_renders(pool, phyre_direct, tmp_path,
                                                              tasks2b):
    from lfid.data.build import DataConfig, build_dataset
    from lfid.data.dataset import PhyreSamples

    cache = StatusCache(tmp_path / "status", 300, create=True, tier=TWO_BALLS)
    build_status_cache(cache, tasks2b, pool, progress=False, use_official=False)
    # A task that some of the 300 actions solve (solved samples and draws near
    # them; PHYRE-2B's random actions rarely solve) and one more.
    solved = next(t for t in tasks2b if (cache.statuses(t) == 1).any())
    tasks = tuple(sorted({solved, next(t for t in tasks2b if t != solved)}))
    config = DataConfig(eval_setup=SETUP, split="test", tasks=tasks, num_actions=300,
                        positives=3, negatives=3, resolution=256, frames=1, near_solved=4)
    build_dataset(config, tmp_path / "data", cache, pool, progress=False)
    samples = PhyreSamples(tmp_path / "data", mode="image")
    assert samples.actions.shape == (len(samples), 6)
    assert (samples.action_index == -1).any(), "near-solved draws of both balls are kept too"
    frames, labels = samples.index_batch(np.arange(len(samples)))
    task_ids = [tasks[i] for i in samples.task_index]
    truth = phyre_direct(tier=TWO_BALLS, task_ids=task_ids, actions=samples.actions.tolist())
    starts = np.concatenate([[0], np.cumsum(truth["lengths"])[:-1]])
    np.testing.assert_array_equal(frames[:, 0], truth["frames"][starts])
    np.testing.assert_array_equal(labels, (truth["statuses"] == 1).astype(np.float32))


def test_every_family_runs_on_the_two_ball_tier_through_an_experiment(pool, cache_dir, tmp_path):
    """The stages of every experiment file on 2b-within at a tiny scale: RAND,
    MEM, the DQN (FiLM of six numbers), the LfI ViT (exp1, exp4), GD (exp2),
    PredRNN and AD serial (exp3), and exp5's degraded dynamics (both balls of
    a perturbed action moved); the tier has no heat map. The pixel ResNet and
    the video CNN read the same inputs as the ViT and GD (test_models runs
    them), so they are left out here to keep the test short."""
    from dataclasses import replace

    from lfid.checkpoints import load_checkpoint
    from lfid.experiment import RECORD, experiment_from_dict, run_experiment
    from lfid.report.experiments import ExperimentRecord, experiment_section
    from test_experiment import TINY_SCALE

    few = {"cpu": {"max_steps": 3, "batch_size": 8, "epochs": 1, "log_every": 1}}
    small = {"cpu": {"positives": 6, "negatives": 6, "near_solved": 0}}
    experiment = experiment_from_dict({
        "name": "tiers", "title": "Tiers", "setups": ["2b-within"], "folds": [0],
        "cells": [
            {"id": "random", "label": "RAND", "scorer": "random", "published": "RAND"},
            {"id": "mem", "label": "MEM", "scorer": "mem"},
            {"id": "dqn", "label": "DQN", "model": "dqn", "input": "scene", "train": few,
             "heatmaps": True},
            {"id": "vit", "label": "ViT", "model": "vit", "train": few, "heatmaps": True,
             "data": small},
            {"id": "gd4", "label": "GD-4", "model": "timesformer", "input": "clip",
             "num_frames": 4, "train": few, "data": small},
            {"id": "predrnn", "label": "PredRNN", "model": "predrnn", "input": "clip",
             "num_frames": 4, "evaluate": False, "train": few, "data": small},
            {"id": "ad", "label": "AD serial", "model": "ad", "input": "clip", "num_frames": 4,
             "predictor_from": "predrnn", "model_config": {"freeze_predictor": True},
             "train": few, "data": small},
        ],
        "ladder": {"of": "gd4", "lfi": "vit", "kinds": {"perturb": [0.05], "still": [1]},
                   "regimes": ["test"], "seeds": [0]},
    }, "tiers.yaml")
    scale = replace(TINY_SCALE, templates=("00100", "00102"))
    folder, stages = run_experiment(experiment, scale, tmp_path / "home", cache_dir, pool,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status"),
                                    log=lambda _: None)
    kinds = [kind for kind, _ in stages]
    assert kinds.count("train") == 5 and "draw heat maps" not in kinds
    rows = {r["cell"]: r for r in json.loads((folder / RECORD).read_text())["records"]}
    assert set(rows) == {"random", "mem", "dqn", "vit", "gd4", "predrnn", "ad",
                         "gd4-perturb-0.05-test", "gd4-still-1-test"}
    assert rows["gd4-perturb-0.05-test"]["dynamics_error"]["pixel_mse"] > 0
    assert "eval" not in rows["predrnn"], "exp3's predictor is trained, not scored"
    for row in (r for cell, r in rows.items() if cell != "predrnn"):
        assert row["eval"]["num_tasks"] == 2
        assert set(row["eval"]["per_template"]) == {"00100", "00102"}
    assert (tmp_path / "status" / "two_balls" / "actions-60" / "manifest.json").exists()
    checkpoint = load_checkpoint(tmp_path / rows["dqn"]["run"] / "checkpoints" / "last.pt")
    assert checkpoint["model_config"]["action_dims"] == 6
    # The report's table has the tier's columns, with nothing published beside them.
    report = "\n".join(experiment_section(ExperimentRecord(folder / RECORD), tmp_path))
    assert "| method | 2b-within: ours | 2b-within: published |" in report
    assert "| RAND | " in report and "PHYRE paper" not in report
    assert "RandomAgent" not in report, "the RAND note's figures are PHYRE-B's"


def test_a_mirrored_two_ball_action_mirrors_both_balls(pool, tasks2b):
    """Augmentation flips the scene left-right; each ball's x goes to 1 - x,
    which is the frame phyre renders of the mirrored action, flipped."""
    from lfid.data.dataset import mirror_actions

    actions = standard_actions(400, tier=TWO_BALLS)
    mirrored = mirror_actions(actions)
    np.testing.assert_array_equal(mirrored[:, [0, 3]], 1 - actions[:, [0, 3]])
    np.testing.assert_array_equal(mirrored[:, [1, 2, 4, 5]], actions[:, [1, 2, 4, 5]])
    # The renders agree: the red pixels' mean column c goes to 253 - c (phyre's
    # rasterisation is offset by two pixels from 255 - c; measured on 171 pairs
    # to within 0.02), the mean row stays.
    task = [tasks2b[0]] * len(actions)
    both = [pool.first_frames(task, a) for a in (actions, mirrored)]
    ok = np.flatnonzero(both[0].valid & both[1].valid)
    assert len(ok) > 20
    red = 1  # the palette index of the action's red balls (lfid.sim.frames)
    for i in ok:
        (rows0, cols0), (rows1, cols1) = (np.nonzero(b.frames[i] == red) for b in both)
        assert abs(cols0.mean() + cols1.mean() - 253) <= 0.1
        assert abs(rows0.mean() - rows1.mean()) <= 0.1
