"""Online agents (MEM-O, and the loop DQN-O runs in) on real tasks: each
task's attempts reach the scorer in order, after the task, and only those."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lfid.errors import LfidError
from lfid.evaluate import EvalConfig, MemorizeScorer, evaluate, rank_candidates
from lfid.online import walk_task
from lfid.sim.protocol import UNKNOWN_STATUS
from lfid.tasks import standard_actions
from replay import walk

CANDIDATES = 300
WEIGHT = 10.0


@pytest.fixture(scope="module")
def cross(pool):
    """Cross fold 0: 12 training tasks and 6 test tasks of two test templates."""
    from lfid.tasks import get_fold

    fold = get_fold("ball_cross_template", 0)
    test = tuple(sorted([t for t in fold.test if t.startswith(fold.test[0][:5])][:3]
                        + [t for t in fold.test if t.startswith(fold.test[-1][:5])][:3]))
    return {"train": tuple(fold.train[::len(fold.train) // 12][:12]), "test": test}


@pytest.fixture(scope="module")
def statuses(pool, cross):
    """Every candidate's status of every train and test task, from the pool."""
    actions = standard_actions(CANDIDATES)
    return {t: pool.statuses([t] * CANDIDATES, actions) for t in cross["train"] + cross["test"]}


def _mem(cross, statuses, weight=WEIGHT):
    train = np.stack([statuses[t] for t in cross["train"]])
    return MemorizeScorer.from_statuses(cross["train"], train, cross["test"],
                                        test_simulation_weight=weight)


def _config(cross, **kwargs):
    return EvalConfig(eval_setup="ball_cross_template", candidates=CANDIDATES,
                      tasks=cross["test"], **kwargs)


class Recorder:
    """Wraps an online scorer and logs every call: ("score", task) and
    ("observe", task, attempted, statuses)."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []
        self.name, self.needs, self.online = inner.name, inner.needs, True

    def describe(self):
        return self.inner.describe()

    def score(self, task_ids, candidate_indices, actions, inputs):
        self.calls += [("score", t) for t in dict.fromkeys(task_ids)]
        return self.inner.score(task_ids, candidate_indices, actions, inputs)

    def observe(self, pool, task_id, candidate_indices, actions, statuses):
        self.calls.append(("observe", task_id, np.array(candidate_indices), np.array(statuses)))
        self.inner.observe(pool, task_id, candidate_indices, actions, statuses)


def test_the_walk_goes_on_past_a_success_to_100_valid_attempts():
    """PHYRE's online agents attempt 100 valid actions even after a success
    (the rest are data too); AUCCESS counts up to the first success."""
    truth = np.array([0, -1, 1, 0] + [-1] * 200, np.int8)
    order = np.arange(len(truth))
    seen = []
    record, attempted, got, simulations = walk_task(
        order, np.full(len(truth), UNKNOWN_STATUS, np.int8),
        lambda idx: seen.extend(idx) or truth[idx])
    assert (record.attempts, record.solved) == (2, True)
    assert (got != 0).sum() == 100 and got[-1] != 0      # stops at the 100th valid
    np.testing.assert_array_equal(attempted, order[:len(attempted)])
    np.testing.assert_array_equal(got, truth[attempted])
    assert simulations == len(seen) and len(seen) - len(attempted) < 16  # ran a little ahead
    known = np.full(len(truth), UNKNOWN_STATUS, np.int8)
    known[0] = 0  # a status scoring revealed is not simulated again
    assert walk_task(order, known, lambda idx: truth[idx])[3] == simulations - 1


def test_an_online_scorer_sees_each_task_after_it_and_only_its_own_attempts(
        pool, cache_dir, tmp_path, cross, statuses):
    scorer = Recorder(_mem(cross, statuses))
    results = evaluate(scorer, _config(cross), pool, tmp_path / "eval", progress=False)
    calls = scorer.calls
    # Task by task in order: ranked, then observed, before the next is ranked.
    assert [c[:2] for c in calls] == [(kind, t) for t in cross["test"]
                                      for kind in ("score", "observe")]
    reference = _mem(cross, statuses)  # the same agent, stepped by hand
    for (_, task_id), (_, observed, attempted, got) in zip(calls[::2], calls[1::2]):
        assert observed == task_id
        order = rank_candidates(reference.score([task_id] * CANDIDATES, np.arange(CANDIDATES),
                                                None, None))
        truth = statuses[task_id][order]
        valid_seen = np.cumsum(truth != 0)
        made = int(np.searchsorted(valid_seen, 100) + 1) if valid_seen[-1] >= 100 else len(order)
        np.testing.assert_array_equal(attempted, order[:made])   # its own attempts, in order
        np.testing.assert_array_equal(got, truth[:made])         # their true statuses, no more
        row = results["tasks"][task_id]
        assert (row["attempts"], row["solved"]) == walk(truth)
        reference.observe(pool, task_id, attempted, None, got)


def test_mem_o_updates_as_phyres_memoize_agent(cross, statuses):
    """PHYRE's MemoizeAgent._eval, relative scoring: an attempted valid action's
    rate becomes (rate * d + w * solved) / (d + w), d its denominator."""
    train = np.stack([statuses[t] for t in cross["train"]])
    positive, negative = (train > 0).sum(0), (train < 0).sum(0)
    denominators = (positive + negative + 1).astype(float)
    rates = positive / denominators
    scorer = _mem(cross, statuses)
    task = next(t for t in cross["test"] if (statuses[t] == 1).any())
    solving = np.flatnonzero(statuses[task] == 1)[:5]
    attempted = np.concatenate([np.setdiff1d(np.arange(40), solving), solving])
    got = statuses[task][attempted]
    assert (got == 1).any() and (got == -1).any()
    scorer.observe(None, task, attempted, None, got)
    for action, status in zip(attempted, got):
        if status != 0:
            successes = rates[action] * denominators[action] + WEIGHT * float(status > 0)
            denominators[action] += WEIGHT
            rates[action] = successes / denominators[action]
    np.testing.assert_allclose(scorer.score([task] * CANDIDATES, np.arange(CANDIDATES), None, None),
                               rates)
    assert scorer.describe()["test_simulation_weight"] == WEIGHT and scorer.name == "mem-o"
    offline = _mem(cross, statuses, weight=0.0)
    offline.observe(None, task, attempted, None, got)  # MEM does not learn
    assert "test_simulation_weight" not in offline.describe() and offline.name == "mem"
    np.testing.assert_allclose(offline.score([task] * 3, np.arange(3), None, None),
                               (positive / (positive + negative + 1))[:3])


def test_an_interrupted_online_evaluation_replays_its_attempts_and_ends_the_same(
        pool, cache_dir, tmp_path, cross, statuses):
    learner = _mem(cross, statuses)
    whole = evaluate(learner, _config(cross), pool, tmp_path / "whole", progress=False)
    folder = tmp_path / "cut"
    evaluate(_mem(cross, statuses), _config(cross), pool, folder, progress=False)
    lines = (folder / "progress.jsonl").read_text().splitlines()
    assert all("attempted" in json.loads(line) for line in lines[1:])
    (folder / "progress.jsonl").write_text("\n".join(lines[:3]) + "\n")  # 2 tasks were done
    (folder / "results.json").unlink()
    scorer = Recorder(_mem(cross, statuses))
    resumed = evaluate(scorer, _config(cross), pool, folder, progress=False)
    assert [c[1] for c in scorer.calls if c[0] == "score"] == list(cross["test"][2:])
    assert resumed["tasks"] == whole["tasks"]
    # It learned from the two replayed tasks as from the others: the same state.
    for key in learner.denominators:
        np.testing.assert_array_equal(scorer.inner.denominators[key], learner.denominators[key])
        np.testing.assert_array_equal(scorer.inner.solved[key], learner.solved[key])


def test_an_online_evaluation_refuses_shards_and_garbled_progress(
        pool, cache_dir, tmp_path, cross, statuses):
    with pytest.raises(LfidError, match="cannot be split into shards"):
        evaluate(_mem(cross, statuses), _config(cross, shard=(0, 2)), pool, tmp_path / "s",
                 progress=False)
    folder = tmp_path / "garbled"
    evaluate(_mem(cross, statuses), _config(cross), pool, folder, progress=False)
    lines = (folder / "progress.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    row["attempted"] = [[CANDIDATES + 5, 1]]
    (folder / "progress.jsonl").write_text("\n".join([lines[0], json.dumps(row)]) + "\n")
    (folder / "results.json").unlink()
    with pytest.raises(LfidError, match="no readable attempts"):
        evaluate(_mem(cross, statuses), _config(cross), pool, folder, progress=False)
