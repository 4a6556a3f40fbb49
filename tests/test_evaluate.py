"""The AUCCESS protocol on a handful of real tasks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lfid.errors import LfidError
from lfid.evaluate import (NEEDS_FIRST_FRAMES, NEEDS_ROLLOUTS, EvalConfig, MemorizeScorer, RandomScorer,
                           ShuffledRandomScorer, evaluate, memorize_scores,
                           memorize_training_split, merge_results, rank_candidates)
from lfid.results_file import summary_table
from lfid.tasks import standard_actions
from replay import walk

CANDIDATES = 300


@pytest.fixture(scope="module")
def tasks(fold0):
    return tuple(next(t for t in fold0.test if t.startswith(p)) for p in ("00000", "00002", "00013", "00022"))


@pytest.fixture(scope="module")
def truth(pool, tasks):
    """Status of every candidate of every task, straight from the pool."""
    actions = standard_actions(CANDIDATES)
    return {t: pool.statuses([t] * CANDIDATES, actions) for t in tasks}


class KnownStatusScorer:
    """Ranks invalid candidates first, then solving ones, then the rest."""

    name, needs = "known", "nothing"

    def __init__(self, truth):
        self.truth = truth

    def describe(self):
        return {"name": self.name}

    def score(self, task_ids, candidate_indices, actions, inputs):
        statuses = np.array([self.truth[t][i] for t, i in zip(task_ids, candidate_indices)])
        return np.select([statuses == 0, statuses == 1], [3.0, 2.0], 0.0)


def _config(tasks, **kwargs):
    return EvalConfig(candidates=CANDIDATES, tasks=tasks, **kwargs)


def test_a_scorer_that_knows_the_answer_solves_at_the_first_attempt(pool, cache_dir, tmp_path,
                                                                    tasks, truth):
    results = evaluate(KnownStatusScorer(truth), _config(tasks), pool, tmp_path,
                       progress=False)
    for task_id in tasks:
        row = results["tasks"][task_id]
        statuses = truth[task_id]
        if (statuses == 1).any():
            # The invalid candidates ranked before it cost no attempt (they are
            # simulated: this scorer needs no frames; a round may look ahead by
            # up to lookahead - 1 candidates past the stopping point).
            assert row["attempts"] == 1 and row["solved"]
            wasted = row["simulations"] - (int((statuses == 0).sum()) + 1)
            assert 0 <= wasted < EvalConfig().lookahead
        else:
            assert row["attempts"] == min(100, int((statuses != 0).sum())) and not row["solved"]
    solvable = sum(bool((truth[t] == 1).any()) for t in tasks)
    assert 0 < solvable < len(tasks), "the sample should hold solvable and unsolvable tasks"
    assert results["auccess"] == pytest.approx(100 * solvable / len(tasks))
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["auccess"] == results["auccess"]
    for key in ("eval_setup", "fold", "candidates", "scorer", "tasks", "per_template", "config",
                "code_version"):
        assert key in on_disk


def test_random_is_phyres_random_agent(pool, cache_dir, tmp_path, tasks, truth):
    """RAND as PHYRE ran it: each task tries the standard order, so it stops
    at the first solving action among the first 100 valid ones."""
    results = evaluate(RandomScorer(), _config(tasks), pool, tmp_path, progress=False)
    for task_id in tasks:
        attempts, solved = walk(truth[task_id])
        assert results["tasks"][task_id]["attempts"] == attempts
        assert results["tasks"][task_id]["solved"] == solved
    assert results["scorer"] == {"name": "random", "order": "standard"}


def test_shuffled_random_is_deterministic_and_the_seed_matters(pool, cache_dir, tmp_path, tasks):
    runs = [evaluate(ShuffledRandomScorer(seed=seed), _config(tasks), pool,
                     tmp_path / str(i), progress=False) for i, seed in enumerate((0, 0, 1))]
    assert runs[0]["tasks"] == runs[1]["tasks"]
    assert runs[0]["tasks"] != runs[2]["tasks"]


def test_mem_is_template_aware_only_when_the_templates_are_the_same():
    train = ["00000:001", "00000:002", "00001:001"]
    statuses = np.array([[1, -1, 0], [1, -1, 0], [-1, 1, 0]], np.int8)
    np.testing.assert_allclose(memorize_scores(statuses), [2 / 4, 1 / 4, 0.0])
    same = MemorizeScorer.from_statuses(train, statuses, ["00000:009", "00001:009"])
    assert same.source["template_aware"]
    scores = same.score(["00001:009"] * 3, np.arange(3), None, None)
    np.testing.assert_allclose(scores, [0.0, 0.5, 0.0])  # template 00001's own order
    fewer = MemorizeScorer.from_statuses(train, statuses, ["00000:009"])  # a subset: not PHYRE's case
    assert not fewer.source["template_aware"]
    np.testing.assert_allclose(fewer.score(["00000:009"] * 3, np.arange(3), None, None),
                               memorize_scores(statuses))
    assert same.describe()["actions"] == 3  # K, said in the results
    with pytest.raises(LfidError, match="knows the first 3 actions"):
        same.score(["00000:009"], np.array([3]), None, None)


def test_mem_never_learns_from_the_split_it_is_evaluated_on():
    assert memorize_training_split("test") == "train+dev"
    assert memorize_training_split("dev") == "train"
    with pytest.raises(LfidError, match="not 'train'"):
        memorize_training_split("train")


def test_mem_through_the_protocol(pool, cache_dir, tmp_path, fold0, tasks, truth):
    """MEM from real statuses of training tasks of the same templates, then
    the official protocol: it tries its learned order on every task."""
    templates = {t.split(":")[0] for t in tasks}
    train = [t for t in fold0.train if t.split(":")[0] in templates][:24]
    actions = standard_actions(CANDIDATES)
    statuses = np.stack([pool.statuses([t] * CANDIDATES, actions) for t in train])
    scorer = MemorizeScorer.from_statuses(train, statuses, tasks)
    results = evaluate(scorer, _config(tasks), pool, tmp_path, progress=False)
    assert f"mem ranks the first {CANDIDATES} standard actions" in summary_table(results)
    for task_id in tasks:  # replay the learned order against the truth
        order = rank_candidates(scorer.score([task_id] * CANDIDATES, np.arange(CANDIDATES),
                                             None, None))
        attempts, solved = walk(truth[task_id][order])
        assert (results["tasks"][task_id]["attempts"], results["tasks"][task_id]["solved"]) == \
            (attempts, solved)


def test_shards_merge_to_the_unsharded_result(pool, cache_dir, tmp_path, tasks):
    whole = evaluate(RandomScorer(), _config(tasks), pool, tmp_path / "whole",
                     progress=False)
    shards = [evaluate(RandomScorer(), _config(tasks, shard=(i, 3)), pool,
                       tmp_path / f"shard{i}", progress=False) for i in range(3)]
    assert sorted(t for s in shards for t in s["tasks"]) == sorted(tasks)
    merged = merge_results([tmp_path / f"shard{i}" / "results.json" for i in range(3)])
    assert merged["tasks"] == whole["tasks"]
    assert merged["auccess"] == pytest.approx(whole["auccess"])
    with pytest.raises(LfidError, match="cover every index"):
        merge_results([tmp_path / "shard0" / "results.json"])


class CountingRandom(RandomScorer):
    """PHYRE's RAND (same fingerprint) that remembers which tasks it scored."""

    def __init__(self):
        super().__init__()
        self.scored = set()

    def score(self, task_ids, candidate_indices, actions, inputs):
        self.scored.update(task_ids)
        return super().score(task_ids, candidate_indices, actions, inputs)


def test_an_interrupted_evaluation_resumes(pool, cache_dir, tmp_path, tasks):
    whole = evaluate(RandomScorer(), _config(tasks), pool, tmp_path, progress=False)
    progress = tmp_path / "progress.jsonl"
    lines = progress.read_text().splitlines()
    finished = [json.loads(line)["task"] for line in lines[1:3]]
    progress.write_text("\n".join(lines[:3]) + '\n{"task": "000')  # 2 tasks done, 1 line cut
    (tmp_path / "results.json").unlink()  # what an interrupted one leaves: no results
    scorer = CountingRandom()
    resumed = evaluate(scorer, _config(tasks), pool, tmp_path, progress=False)
    assert resumed["tasks"] == whole["tasks"]
    # The finished tasks were not evaluated again; the cut one and the rest were.
    assert scorer.scored == set(tasks) - set(finished) and len(scorer.scored) == len(tasks) - 2
    # The cut line is gone: every line of the file is whole JSON again.
    assert all(json.loads(line) for line in progress.read_text().splitlines())
    with pytest.raises(LfidError, match="another configuration"):
        evaluate(ShuffledRandomScorer(seed=5), _config(tasks), pool, tmp_path,
                 progress=False)


class _Recording:
    """Would rank invalid candidates first (the trap: they must cost no
    attempt) and records each task's scores, and the pairs it was shown, so
    a test can replay the order."""

    def __init__(self):
        self.scores, self.seen = {}, set()

    def describe(self):
        return {"name": self.name}

    def keep(self, task_ids, candidate_indices, scores):
        for task_id, index, value in zip(task_ids, candidate_indices, scores):
            self.scores.setdefault(task_id, np.zeros(CANDIDATES))[index] = value
            self.seen.add((task_id, int(index)))
        return scores


class InvalidFirstFrames(_Recording):
    name, needs = "invalid-first-frames", NEEDS_FIRST_FRAMES

    def score(self, task_ids, candidate_indices, actions, inputs):
        blank = ~inputs.valid
        return self.keep(task_ids, candidate_indices, blank * 10.0 + actions[:, 2])


class InvalidFirstRollouts(_Recording):
    name, needs = "invalid-first-rollouts", NEEDS_ROLLOUTS
    max_frames = 2

    def score(self, task_ids, candidate_indices, actions, inputs):
        blank = inputs.statuses == 0
        return self.keep(task_ids, candidate_indices, blank * 10.0 + actions[:, 0])


@pytest.mark.parametrize("scorer_class", [InvalidFirstFrames, InvalidFirstRollouts])
def test_invalid_candidates_cost_no_attempt_as_phyre_counts(pool, cache_dir, tmp_path, tasks,
                                                            truth, phyre_direct, scorer_class):
    """End to end through evaluate(): a first-frame and a rollout scorer that
    would put every invalid candidate first are never shown one (their inputs
    tell it invalid, so it ranks last unscored), and score what
    phyre.Evaluator gives for the same attempt log (each task's candidates
    in that order, as an agent walks them: to the first success or the 100th
    valid attempt; phyre.Evaluator itself skips the invalid ones)."""
    scorer = scorer_class()
    results = evaluate(scorer, _config(tasks), pool, tmp_path, progress=False)
    log = []
    for index, task_id in enumerate(tasks):
        invalid = truth[task_id] == 0
        assert invalid.any()
        assert not {(task_id, int(i)) for i in np.flatnonzero(invalid)} & scorer.seen
        assert {(task_id, int(i)) for i in np.flatnonzero(~invalid)} <= scorer.seen
        order = rank_candidates(scorer.scores[task_id], invalid)
        valid = 0
        for status in truth[task_id][order]:
            log.append([index, int(status)])
            valid += status != 0
            if status == 1 or valid == 100:
                break
    phyre_value = phyre_direct(evaluator_runs=[{"task_ids": list(tasks), "log": log}])["auccess"][0]
    assert results["auccess"] == pytest.approx(100 * phyre_value)
    assert results["auccess"] > 0


def test_first_frame_scorer_gets_the_frames_of_its_pairs(pool, cache_dir, tmp_path, tasks,
                                                         truth):
    class BallSize:
        name, needs = "ball-size", NEEDS_FIRST_FRAMES
        seen = 0

        def describe(self):
            return {"name": self.name}

        def score(self, task_ids, candidate_indices, actions, inputs):
            assert inputs.frames.shape == (len(task_ids), 256, 256)
            self.seen += len(task_ids)
            return (inputs.frames == 1).sum(axis=(1, 2)).astype(float)  # red pixels

    class InvalidFirst(BallSize):
        def score(self, *args):
            return -super().score(*args)  # blank (invalid) frames first

    scorer = BallSize()
    results = evaluate(scorer, _config(tasks[:2]), pool, tmp_path / "a", progress=False)
    assert scorer.seen == sum((truth[t] != 0).sum() for t in tasks[:2])  # the valid ones
    assert results["scoring_inputs_per_task"] == CANDIDATES  # every candidate rendered
    # The first frames revealed which candidates are invalid: none of those is
    # simulated, whatever their rank.
    flipped = evaluate(InvalidFirst(), _config(tasks[:2]), pool, tmp_path / "b",
                       progress=False)
    for results_ in (results, flipped):
        for row in results_["tasks"].values():
            assert row["simulations"] <= row["attempts"] + 3  # + at most one round's lookahead


def test_ranking_breaks_ties_by_index():
    np.testing.assert_array_equal(rank_candidates(np.array([0.5, 1.0, 0.5, 1.0])), [1, 3, 0, 2])
    with pytest.raises(LfidError, match="NaN"):
        rank_candidates(np.array([0.1, np.nan]))
    # Known invalid candidates go last, by index, whatever they hold.
    np.testing.assert_array_equal(
        rank_candidates(np.array([-0.2, np.nan, -0.9, 5.0]), np.array([False, True, False, True])),
        [0, 2, 1, 3])


@pytest.mark.parametrize("kwargs, message", [
    ({"candidates": 0}, "candidates must be"),
    ({"shard": (3, 3)}, "shard must be"),
    ({"split": "validation"}, "Unknown split"),
    ({"fold": 11}, "Fold must be"),
])
def test_bad_configs_fail_clearly(kwargs, message):
    with pytest.raises(LfidError, match=message):
        EvalConfig(**kwargs)


def test_tasks_outside_the_split_are_refused(pool, cache_dir, tmp_path, fold0):
    with pytest.raises(LfidError, match="is not in the test split"):
        evaluate(RandomScorer(), EvalConfig(candidates=10, tasks=(fold0.train[0],)), pool, tmp_path, progress=False)


def test_chunks_across_tasks_give_the_orders_of_one_chunk_per_task(pool, tasks):
    """Scoring in chunks that straddle tasks (7 pairs, overlapped with the
    next chunk's rendering) gives every task the order and revealed
    statuses of scoring it alone, and the scorer sees each pair's own frame."""
    from lfid.evaluate import score_tasks

    class RedPixels:
        name, needs = "red", NEEDS_FIRST_FRAMES

        def __init__(self):
            self.pairs = []

        def describe(self):
            return {"name": self.name}

        def score(self, task_ids, candidate_indices, actions, inputs):
            self.pairs += list(zip(task_ids, candidate_indices.tolist()))
            # The ball's red pixels, told apart by the action's x (ties are rare).
            return (inputs.frames == 1).sum(axis=(1, 2)) + actions[:, 0]

    candidates = standard_actions(40)
    straddling, alone = RedPixels(), RedPixels()
    orders, revealed = score_tasks(straddling, tasks[:3], candidates, pool, chunk=7,
                                   progress=False)
    for task in tasks[:3]:
        order, known = score_tasks(alone, [task], candidates, pool, chunk=40, progress=False)
        np.testing.assert_array_equal(orders[task], order[task])
        np.testing.assert_array_equal(revealed[task], known[task])
    valid = {t: pool.first_frames([t] * 40, candidates).valid for t in tasks[:3]}
    assert sorted(straddling.pairs) == sorted((t, i) for t in tasks[:3]
                                              for i in np.flatnonzero(valid[t]).tolist())


def test_invalid_candidates_are_not_scored_and_change_no_attempt(pool, tasks):
    """Candidates that the first frame shows invalid are left unscored and
    ranked last; the valid ones keep the order that scoring every candidate
    gives, so the walk makes the same attempts."""
    from lfid.evaluate import score_tasks

    class BallArea:
        name, needs = "ball-area", NEEDS_FIRST_FRAMES

        def __init__(self):
            self.scored = 0

        def describe(self):
            return {"name": self.name}

        def score(self, task_ids, candidate_indices, actions, inputs):
            self.scored += len(task_ids)
            # Below 0 (a ball has red pixels), where an unscored 0 would rank first.
            return -(inputs.frames == 1).sum(axis=(1, 2)) - actions[:, 1]

    candidates = standard_actions(60)
    scorer = BallArea()
    orders, revealed = score_tasks(scorer, tasks[:4], candidates, pool, chunk=25, progress=False)
    invalid_somewhere = False
    for task in tasks[:4]:
        inputs = pool.first_frames([task] * 60, candidates)
        invalid = np.flatnonzero(~inputs.valid)
        invalid_somewhere |= len(invalid) > 0
        every = rank_candidates(BallArea().score([task] * 60, np.arange(60), candidates, inputs))
        np.testing.assert_array_equal(orders[task][:60 - len(invalid)],
                                      every[inputs.valid[every]])
        np.testing.assert_array_equal(orders[task][60 - len(invalid):], invalid)
        np.testing.assert_array_equal(revealed[task][invalid], 0)
    assert invalid_somewhere  # else the test shows nothing
    assert scorer.scored == sum(pool.first_frames([t] * 60, candidates).valid.sum()
                                for t in tasks[:4])


def test_a_one_frame_timesformer_scores_from_first_frames(pool, cache_dir, tmp_path, tasks):
    """TimeSformer on 1 frame reads the first frame (one render per
    candidate), which is the rollout's frame 0: the same scores as from
    rollouts, and only the attempts are simulated."""
    import torch

    from lfid.scoring import ModelScorer
    from lfid.sim.pool import Rollouts
    from lfid.train import TrainConfig, train

    from lfid.data.build import DataConfig, build_dataset
    from lfid.data.cache import StatusCache, build_status_cache

    run, data = tmp_path / "run", tmp_path / "data"

    cache = StatusCache(tmp_path / "status", 100, create=True)
    build_status_cache(cache, tasks[:2], pool, progress=False)
    build_dataset(DataConfig(split="test", tasks=tasks[:2], num_actions=100, positives=4,
                             negatives=4, frames=2), data, cache, pool, progress=False)
    torch.manual_seed(0)
    train(TrainConfig(train_data=str(data), model="timesformer", input="clip", num_frames=1,
                      model_config={"preset": "cpu", "num_frames": 1}, max_steps=1,
                      batch_size=4, epochs=1, log_every=1), run, progress=False)
    scorer = ModelScorer(run)
    assert scorer.needs == NEEDS_FIRST_FRAMES
    actions = standard_actions(CANDIDATES)
    pairs = [tasks[0]] * CANDIDATES
    first = pool.first_frames(pairs, actions, resolution=scorer.resolution)
    rollouts = pool.rollouts(pairs, actions, stride=60, max_frames=1,
                             resolution=scorer.resolution)
    from_first = scorer.score(pairs, np.arange(CANDIDATES), actions, first)
    scorer.needs = NEEDS_ROLLOUTS  # what it asked for before
    from_rollouts = scorer.score(pairs, np.arange(CANDIDATES), actions,
                                 Rollouts(rollouts.statuses, rollouts.frames))
    valid = rollouts.statuses != 0
    np.testing.assert_array_equal(from_first[valid], from_rollouts[valid])
    scorer.needs = NEEDS_FIRST_FRAMES
    results = evaluate(scorer, _config(tasks[:2]), pool, tmp_path / "eval",
                       progress=False)
    assert results["scorer_needs"] == NEEDS_FIRST_FRAMES
    assert all(r["simulations"] <= r["attempts"] + 4 for r in results["tasks"].values())
