"""exp5's degraded dynamics on real rollouts: deterministic per seed, the
identity at level 0, an error that grows with the level; and exp5 end to end
at the tiny scale, its attempts replayed against the true statuses."""

from __future__ import annotations

from lfid.experiment.options import ExperimentOptions

import json
from pathlib import Path

import numpy as np
import pytest

from lfid.sim.clips import rollout_clips as true_clips
from lfid.degrade import (KINDS, MAX_DRAWS, Degradation, degraded_clips, dynamics_error,
                          perturbed_draws)
from lfid.errors import LfidError
from lfid.tasks import standard_actions

LEVELS = {"perturb": (0.01, 0.05, 0.2), "blur": (0.005, 0.02, 0.06),
          "displace": (0.01, 0.04, 0.12), "still": (1.0, 1.0, 1.0)}


@pytest.fixture(scope="module")
def pairs():
    """60 standard actions on each of two tasks with moving bodies."""
    actions = standard_actions(60)
    return (["00000:000"] * 60 + ["00002:007"] * 60, np.concatenate([actions, actions]),
            np.concatenate([np.arange(60), np.arange(60)]))


@pytest.fixture(scope="module")
def truth(pool, pairs):
    tasks, actions, _ = pairs
    return true_clips(pool, tasks, actions, 4, 64)


@pytest.mark.parametrize("kind", KINDS)
def test_level_zero_is_the_identity_and_levels_are_deterministic(kind, pool, pairs, truth):
    tasks, actions, indices = pairs
    clips, statuses = truth
    zero = degraded_clips(pool, Degradation(kind, 0.0), tasks, actions, indices, 4, 64)
    assert np.array_equal(zero.frames, clips)  # byte-identical
    level = LEVELS[kind][1]
    once = degraded_clips(pool, Degradation(kind, level, seed=3), tasks, actions, indices, 4, 64)
    again = degraded_clips(pool, Degradation(kind, level, seed=3), tasks, actions, indices, 4, 64)
    other = degraded_clips(pool, Degradation(kind, level, seed=4), tasks, actions, indices, 4, 64)
    assert np.array_equal(once.frames, again.frames)
    # The seed draws perturbed actions and directions; a blur and a still clip draw nothing.
    assert np.array_equal(once.frames, other.frames) == (kind in ("blur", "still"))
    assert not np.array_equal(once.frames, clips)
    # The first frame is the true scene (what a dynamics model is given).
    assert np.array_equal(once.frames[:, 0], clips[:, 0])
    # A sample's degradation does not depend on the batch it comes in.
    part = slice(30, 90)
    alone = degraded_clips(pool, Degradation(kind, level, seed=3), tasks[part], actions[part],
                           indices[part], 4, 64)
    assert np.array_equal(alone.frames, once.frames[part])


@pytest.mark.parametrize("kind", ("perturb", "blur", "displace"))
def test_the_measured_error_grows_with_the_level(kind, pool, pairs, truth):
    tasks, actions, indices = pairs
    clips, statuses = truth
    valid = statuses != 0
    errors = [dynamics_error(clips[valid], degraded_clips(
        pool, Degradation(kind, level), tasks, actions, indices, 4, 64).frames[valid], 4)
        for level in (0.0,) + LEVELS[kind]]
    for key in ("pixel_mse", "position_error"):
        values = [e[key] for e in errors]
        assert values[0] == 0.0
        assert all(a < b for a, b in zip(values, values[1:])), (key, values)


def test_perturbed_rollouts_start_from_the_true_scene_and_reveal_no_status(pool, pairs, truth):
    tasks, actions, indices = pairs
    clips, statuses = truth
    degradation = Degradation("perturb", 0.05)
    result = degraded_clips(pool, degradation, tasks, actions, indices, 4, 64)
    assert np.array_equal(result.known == 0, statuses == 0)  # validity of the true action only
    assert (result.known[statuses != 0] == 2).all()
    assert (result.frames[statuses == 0] == 0).all()  # invalid: blank, as the scorers do
    draws = perturbed_draws(degradation, tasks, actions, indices)
    assert draws.shape == (MAX_DRAWS, len(tasks), 3) and (draws >= 0).all() and (draws <= 1).all()
    # Frames 1.. are the rollout of the draw that was used.
    used = [i for i in np.flatnonzero(statuses != 0) if result.draws[i] < MAX_DRAWS][:10]
    expected, _ = true_clips(pool, [tasks[i] for i in used],
                             draws[result.draws[used], used], 4, 64)
    assert np.array_equal(result.frames[used, 1:], expected[:, 1:])


def test_a_two_ball_action_is_perturbed_in_all_six_numbers():
    """PHYRE-2B's actions are 6 numbers (two balls); each is perturbed, the
    draws stay in the action space, and a one-ball action's draws are what
    they were before the tier (the same generator, 3 numbers a draw)."""
    degradation = Degradation("perturb", 0.05, seed=1)
    two = np.full((4, 6), 0.5)
    draws = perturbed_draws(degradation, ["01000:000"] * 4, two, range(4))
    assert draws.shape == (MAX_DRAWS, 4, 6) and (draws >= 0).all() and (draws <= 1).all()
    assert (draws != np.float32(0.5)).all(), "every number of both balls moves"
    one = perturbed_draws(degradation, ["00000:000"] * 4, np.full((4, 3), 0.5), range(4))
    noise = degradation.rng("00000:000", 2).standard_normal((MAX_DRAWS, 3))
    np.testing.assert_allclose(one[:, 2], np.clip(0.5 + 0.05 * noise, 0, 1), rtol=1e-6)


@pytest.mark.parametrize("kind, level, seed, message", [
    ("smudge", 0.1, 0, "Unknown degradation"), ("blur", 2.0, 0, "from 0 to 1"),
    ("blur", 0.1, -1, "non-negative integer")])
def test_bad_degradations_fail_with_one_sentence(kind, level, seed, message):
    with pytest.raises(LfidError, match=message):
        Degradation(kind, level, seed)


def test_exp5_loads_with_its_ladder():
    from lfid.experiment import load_experiment

    exp5 = load_experiment("exp5")
    cells = {c.id: c for c in exp5.cells}
    rungs = [c for c in exp5.cells if c.degrade]
    assert sorted((c.degrade["kind"], c.degrade["level"]) for c in rungs if c.seed == 0) == [
        ("blur", 0.02), ("still", 1)]
    assert {c.degrade["regime"] for c in rungs} == {"test"}
    # Three seeds of every rung, of GD-4, of the GD-1 line and of the ViT reference,
    # each file cell's copies in its group (one report row over seeds).
    groups = {}
    for cell in exp5.cells:
        groups.setdefault(cell.group or cell.id, []).append(cell.seed)
    assert all(groups[g] == [0, 1, 2] for g in groups if g != "random")
    assert exp5.ladder["lfi"] == "gd-nf1" and cells["gd-nf1"].num_frames == 1
    # Every rung is the exp2 cell it degrades, but for the degradation.
    exp2 = {c.id: c for c in load_experiment("exp2").cells}
    for cell in rungs:
        assert (cell.model, cell.num_frames, cell.train) == (
            exp2["gd-nf4"].model, exp2["gd-nf4"].num_frames, exp2["gd-nf4"].train)
    assert cells["gd-nf4"].train == exp2["gd-nf4"].train


TINY_GD = {"max_steps": 6, "batch_size": 8, "epochs": 1, "log_every": 1}
TINY5 = {
    "name": "tiny5", "title": "Tiny exp5", "setups": ["within"], "folds": [0],
    "figures": ["dynamics_ladder"],
    "cells": [
        {"id": "vit", "label": "ViT (LfI)", "model": "vit", "train": {"cpu": TINY_GD}},
        {"id": "gd-nf4", "label": "TimeSformer, 4 frames", "model": "timesformer",
         "input": "clip", "num_frames": 4, "train": {"cpu": TINY_GD}},
    ],
    "ladder": {"of": "gd-nf4", "lfi": "vit",
               "kinds": {"perturb": [0.05], "blur": [0.02], "still": [1]},
               "regimes": ["test", "train"], "seeds": [0]},
}


def test_exp5_end_to_end_on_the_tiny_scale(tmp_path, pool, cache_dir):
    from test_experiment import TINY_SCALE

    from lfid.evaluate import rank_candidates
    from lfid.experiment import RECORD, experiment_from_dict, run_experiment
    from lfid.report.experiments import write_report
    from lfid.scoring import DegradedClipScorer
    from replay import walk

    experiment = experiment_from_dict(TINY5, "tiny5.yaml")
    home = tmp_path / "home"
    folder, stages = run_experiment(experiment, TINY_SCALE, home, cache_dir, pool,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status"),
                                    log=lambda _: None)
    # Trained: ViT, GD, and one GD per rung of the train regime; the test
    # regime reuses the GD run.
    assert [s for s, _ in stages].count("train") == 5
    rows = {r["cell"]: r for r in json.loads((folder / RECORD).read_text())["records"]}
    for kind in ("perturb-0.05", "blur-0.02", "still-1"):
        tested, trained = rows[f"gd-nf4-{kind}-test"], rows[f"gd-nf4-{kind}-train"]
        assert tested["run"] == rows["gd-nf4"]["run"] != trained["run"]
        assert tested["dynamics_error"] == trained["dynamics_error"]
        assert tested["dynamics_error"]["pixel_mse"] > 0
        assert tested["eval"]["folder"] != rows["gd-nf4"]["eval"]["folder"]
    # The perturbed scorer's attempts, replayed on the true statuses.
    cell = next(c for c in experiment.cells if c.id == "gd-nf4-perturb-0.05-test")
    results = json.loads((Path(rows[cell.id]["eval"]["folder"]) / "results.json").read_text())
    scorer = DegradedClipScorer(Path(rows[cell.id]["run"]), cell.degradation)
    candidates = standard_actions(TINY_SCALE.candidates)
    indices = np.arange(len(candidates))
    for task, row in results["tasks"].items():
        tasks = [task] * len(candidates)
        scores = scorer.score(tasks, indices, candidates,
                              scorer.fetch(pool, tasks, indices, candidates))
        order = rank_candidates(scores)
        attempts, solved = walk(pool.statuses(tasks, candidates)[order])
        assert (row["attempts"], row["solved"]) == (attempts, solved)

    report = write_report([folder / RECORD], tmp_path / "report" / "report.md").read_text()
    assert "Where GD 4-frame falls to ViT (LfI)" in report
    assert (tmp_path / "report" / "tiny5-within-ladder.png").exists()
    assert "| perturb | 0.05 | test | 0." in report and "| blur | 0.02 | train | 0." in report
    assert "| still | 1 | test | 0." in report

    again, stages = run_experiment(experiment, TINY_SCALE, home, cache_dir, pool,
                                   ExperimentOptions(progress=False,
                                                     status_root=tmp_path / "status"),
                                   log=lambda _: None)
    assert stages == []


def test_the_crossing_is_interpolated_between_rungs():
    from lfid.report.ladder import crossing

    # 30 at error 0, 20 at 0.01, 10 at 0.02; LfI at 15: halfway from 0.01 to 0.02.
    assert crossing([0.0, 0.01, 0.02], [30.0, 20.0, 10.0], 15.0) == pytest.approx(0.015)
    assert crossing([0.0, 0.01], [10.0, 5.0], 15.0) == 0.0  # GD below LfI from the start
    assert crossing([0.0, 0.01], [30.0, 25.0], 15.0) == float("inf")
    # The first fall counts, not a later recovery.
    assert crossing([0.0, 0.01, 0.02, 0.04], [30.0, 10.0, 20.0, 5.0], 20.0) == \
        pytest.approx(0.005)


def _results_folder(tmp_path, name, solved):
    from test_experiment import _results_with

    return _results_with(tmp_path, name, solved)


def _ladder_record(tmp_path, errors=None) -> Path:
    """An exp5 record.json (3 seeds) with hand-picked per-task results, 50
    tasks each solved at the first attempt or not: AUCCESS = 2 x solved.
    GD-4 40, GD-1 24 / 26 / 28 over the seeds (mean 26), ViT 60, random 10;
    perturb 0.02 and 0.1: 30 and 10 at errors 0.002 and 0.004; blur: 36 at
    0.003; displace: 24 at 0.001; still: 26 at 0.005."""
    from dataclasses import asdict

    from test_experiment import _results_with

    import yaml

    from lfid.experiment import RECORD, SCALES, experiment_from_dict
    from lfid.experiment.spec import experiments_folder

    # exp5's file with perturb added back (the cpu run leaves it out for time).
    data = yaml.safe_load(next(experiments_folder().glob("exp5*.yaml")).read_text())
    data["ladder"]["kinds"] = {"perturb": [0.02, 0.1], "blur": [0.02], "displace": [0.05],
                               "still": [1]}
    experiment = experiment_from_dict(data, "exp5.yaml")
    rungs = {("perturb", 0.02): (15, 0.002), ("perturb", 0.1): (5, 0.004),
             ("blur", 0.02): (18, 0.003), ("displace", 0.05): (12, 0.001),
             ("still", 1): (13, 0.005)}
    rungs.update(errors or {})
    records = []
    for cell in experiment.cells:
        seed = cell.seed
        if cell.degrade:
            solved, error = rungs[(cell.degrade["kind"], cell.degrade["level"])]
        else:
            solved = {"random": 5, "vit": 30, "gd-nf1": 12 + seed, "gd-nf4": 20}[
                cell.group or cell.id]
        row = {"cell": cell.id, "label": cell.label, "eval_setup": "ball_within_template",
               "fold": 0, "eval": {"auccess": 2.0 * solved, "num_tasks": 50, "candidates": 1000,
                                   "seconds": 1.0, "per_template": {},
                                   "folder": _results_folder(tmp_path, cell.id, solved)}}
        if cell.degrade:
            row["dynamics_error"] = {"pixel_mse": error, "position_error": 0.01,
                                     "missing": 0.0, "samples": 10}
        records.append(row)
    path = tmp_path / "exp5" / RECORD
    path.parent.mkdir()
    path.write_text(json.dumps({"experiment": json.loads(json.dumps(asdict(experiment))),
                                "scale": asdict(SCALES["cpu"]), "records": records}))
    return path


def test_the_ladder_report_reads_the_crossing_against_gd1_over_seeds(tmp_path):
    from lfid.report.experiments import write_report

    text = write_report([_ladder_record(tmp_path)], tmp_path / "out" / "report.md").read_text()
    # Against GD-1's seed mean (26), not the ViT (60, from which every curve starts below):
    # perturb falls from 30 at 0.002 to 10 at 0.004, so 0.002 + 4/20 x 0.002.
    row = next(line for line in text.splitlines() if line.startswith("| perturb | test |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[2] == "0.0024"
    low, high = (float(v) for v in cells[3].split(" - "))
    assert low <= 0.0024 <= high and low < high
    assert "| blur | test | never |" in text
    assert "| displace | test | 0.0009 |" in text  # 40 -> 24 over 0.001: 14/16 of it
    assert "| still | test |" not in text  # one point: the far end, no curve
    assert "| still | 1 | test | 0.0050 | 0.0100 | 26.00 ± 0.00 (3 seeds) | +0.00 [" in text
    assert "| perturb | 0.02 | test | 0.0020 | 0.0100 | 30.00 ± 0.00 (3 seeds) | +4.00 [" in text
    assert "| none | 0 | – | 0 | 0 | 40.00 ± 0.00 (3 seeds) | +14.00 [" in text
    assert "The measured error rises with the level on every kind with more than one level." \
        in text
    # The ordering lines rank the cells; the rungs are compared with GD-1 in their own table.
    ordering = next(line for line in text.splitlines() if line.startswith("- within (1 fold"))
    assert "ViT (LfI) 60.00" in ordering and "degraded" not in ordering
    assert "AD models are not placed" in text and "neighbouring action" in text
    assert (tmp_path / "out" / "exp5-within-ladder.png").stat().st_size > 0


def test_a_curve_below_the_line_from_the_start_crosses_at_zero(tmp_path):
    from lfid.report.experiments import write_report

    # GD-4 at 20 against GD-1's 26: dynamics never pay, whatever the error.
    path = _ladder_record(tmp_path, {("perturb", 0.02): (15, 0.002)})
    data = json.loads(path.read_text())
    for row in data["records"]:
        if row["cell"].startswith("gd-nf4") and "dynamics_error" not in row:
            row["eval"]["folder"] = _results_folder(tmp_path / "low", row["cell"], 10)
    path.write_text(json.dumps(data))
    text = write_report([path], tmp_path / "out" / "report.md").read_text()
    assert "| perturb | test | 0 (below from the start) |" in text


def test_an_unfinished_ladder_reports_the_seeds_every_cell_has(tmp_path):
    from lfid.report.experiments import write_report

    path = _ladder_record(tmp_path)
    data = json.loads(path.read_text())
    # Seed 2 has run only its GD-4 cell so far.
    data["records"] = [r for r in data["records"]
                       if not r["cell"].endswith("-s2") or r["cell"] == "gd-nf4-s2"]
    path.write_text(json.dumps(data))
    text = write_report([path], tmp_path / "out" / "report.md").read_text()
    assert "means over 2 seeds (of the 3 planned: the rest have not run yet)" in text
    assert "| perturb | 0.02 | test | 0.0020 | 0.0100 | 30.00 ± 0.00 (2 seeds) |" in text
    # GD-1's first two seeds: 24 and 26, so the line is 25 and perturb crosses at 0.002 + 5/20 x 0.002.
    assert "| perturb | test | 0.0025 |" in text


def test_the_ladder_report_says_where_the_error_does_not_rise(tmp_path):
    from lfid.report.experiments import write_report

    path = _ladder_record(tmp_path, {("perturb", 0.1): (5, 0.001)})
    text = write_report([path], tmp_path / "out" / "report.md").read_text()
    assert ("The measured error does not rise with the level: perturb (test) 0.02 -> 0.1 "
            "gives 0.0020 -> 0.0010.") in text


def _scene() -> np.ndarray:
    """uint8 (1, 4, 64, 64): a black floor, two gray boxes and the red ball,
    the same in every frame (what moves is up to the degradation)."""
    frame = np.zeros((64, 64), np.uint8)
    frame[60:, :] = 6  # black static floor
    frame[10:18, 8:16] = 5  # gray box, left
    frame[10:18, 44:52] = 5  # gray box, right
    frame[40:46, 30:36] = 1  # red ball
    return np.repeat(frame[None, None], 4, axis=1)


def test_displace_moves_each_body_its_own_way_by_the_level():
    from scipy.ndimage import center_of_mass, label

    from lfid.degrade import displace_frames

    clips = _scene()
    out = displace_frames(clips, Degradation("displace", 0.05, seed=1), ["00000:000"], [0])
    assert np.array_equal(out[:, 0], clips[:, 0])
    assert np.array_equal(out[0, 1] == 6, clips[0, 1] == 6)  # static bodies stay
    moves = []
    for t in (1, 2, 3):
        labels, count = label(out[0, t] == 5)
        assert count == 2  # both boxes, whole: moved, not cut
        before = sorted(center_of_mass(clips[0, t] == 5, *label(clips[0, t] == 5)[:1],
                                       index=[1, 2]), key=lambda c: c[1])
        after = sorted(center_of_mass(out[0, t] == 5, labels, index=[1, 2]), key=lambda c: c[1])
        steps = [np.subtract(a, b) for a, b in zip(after, before)]
        for step in steps:
            assert np.hypot(*step) == pytest.approx(0.05 * t * 64, abs=1.0)
        moves.append(steps)
        assert (out[0, t] == 5).sum() == (clips[0, t] == 5).sum()  # same shapes
    # The two boxes, one colour, went different ways (a colour-wide shift would not).
    assert np.hypot(*(moves[2][0] - moves[2][1])) > 2.0


def test_blur_is_a_gaussian_blur_requantised_to_the_palette():
    from scipy.ndimage import label

    from lfid.degrade import blur_frames

    clips = _scene()
    out = blur_frames(clips, Degradation("blur", 0.02), ["00000:000"], [0])
    assert np.array_equal(out, blur_frames(clips, Degradation("blur", 0.02, seed=5),
                                           ["00000:000"], [0]))  # no draw
    assert set(np.unique(out)) <= set(np.unique(clips))  # palette colours only
    for t in (1, 2, 3):
        for colour in (1, 5, 6):
            # A blur rounds bodies; it scatters no pixels (a speckle would).
            assert label(out[0, t] == colour)[1] <= label(clips[0, t] == colour)[1]
        # Wider with time: the box's corners round off more and more.
    corners = [int((out[0, t, 10:18, 8:16] == 5).sum()) for t in (1, 2, 3)]
    assert corners[0] > corners[1] > corners[2] and corners[0] < 64


def test_still_repeats_the_first_frame():
    from lfid.degrade import still_frames

    clips = _scene()
    clips[0, 2, 40:46, 30:36] = 0  # the ball moved away in frame 2
    out = still_frames(clips, Degradation("still", 1.0), ["00000:000"], [0])
    assert all(np.array_equal(out[0, t], clips[0, 0]) for t in range(4))
    with pytest.raises(LfidError, match="still rung repeats frame 0"):
        Degradation("still", 0.5)
