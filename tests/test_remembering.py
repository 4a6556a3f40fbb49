"""The simulator that remembers scoring inputs, on the real pool."""

from __future__ import annotations

import numpy as np
import pytest

from lfid.evaluate import NEEDS_ROLLOUTS, EvalConfig, evaluate
from lfid.sim.remembering import RememberingSimulator
from lfid.tasks import standard_actions
from pool_calls import PoolCalls

TASKS = ("00000:000", "00002:007")


def test_a_repeated_call_is_answered_from_memory_with_the_pools_result(pool):
    actions = standard_actions(40)
    task_ids = [TASKS[0]] * 20 + [TASKS[1]] * 20
    reached = PoolCalls(pool)
    remembering = RememberingSimulator(reached)
    first = remembering.rollouts(task_ids, actions, stride=60, max_frames=4, resolution=32,
                                 truncate=True)
    again = remembering.rollouts(task_ids, actions, stride=60, max_frames=4, resolution=32,
                                 truncate=True)
    assert again is first and reached.calls == ["rollouts"]
    assert (remembering.hits, remembering.misses) == (1, 1)
    direct = pool.rollouts(task_ids, actions, stride=60, max_frames=4, resolution=32,
                           truncate=True)
    assert np.array_equal(first.statuses, direct.statuses)
    assert all(np.array_equal(a, b) for a, b in zip(first.frames, direct.frames))
    with pytest.raises(ValueError):  # read-only: no caller changes another's inputs
        first.frames[0][...] = 0
    # Other options, actions or tasks are other calls.
    remembering.rollouts(task_ids, actions, stride=60, max_frames=8, resolution=32,
                         truncate=True)
    remembering.first_frames(task_ids, actions, resolution=32)
    remembering.first_frames(task_ids[::-1], actions, resolution=32)
    frames = remembering.first_frames(task_ids, actions, resolution=32)
    assert reached.calls == ["rollouts", "rollouts", "first_frames", "first_frames"]
    assert np.array_equal(frames.frames, pool.first_frames(task_ids, actions, 32).frames)
    # Everything else is the pool's, not remembered.
    remembering.statuses(task_ids, actions)
    remembering.statuses(task_ids, actions)
    assert reached.calls[-2:] == ["statuses", "statuses"]


def test_beyond_its_budget_it_forgets_the_least_recently_used(pool):
    actions = standard_actions(10)
    one = pool.first_frames([TASKS[0]] * 10, actions, resolution=32)
    size = one.frames.nbytes + one.valid.nbytes
    reached = PoolCalls(pool)
    remembering = RememberingSimulator(reached, max_bytes=2 * size)
    for task in (TASKS[0], TASKS[1], TASKS[0], "00013:011", TASKS[0], TASKS[1]):
        remembering.first_frames([task] * 10, actions, resolution=32)
    # Kept at most two: 00002 was the least recently used when 00013 came.
    assert reached.calls == ["first_frames"] * 4
    reached = PoolCalls(pool)  # a budget of 0 keeps nothing: every call reaches the pool
    keeping_nothing = RememberingSimulator(reached, max_bytes=0)
    for _ in range(2):
        keeping_nothing.first_frames([TASKS[0]] * 10, actions, resolution=32)
    assert reached.calls == ["first_frames"] * 2


class LastFrameRed:
    """Ranks candidates by the red pixels of their rollout's last frame."""

    name, needs, resolution, max_frames = "last-frame-red", NEEDS_ROLLOUTS, 32, 4

    def describe(self):
        return {"name": self.name}

    def score(self, task_ids, candidate_indices, actions, inputs):
        return np.array([float((f[-1] == 1).sum()) if len(f) else -1.0 for f in inputs.frames])


def test_two_evaluations_through_it_simulate_the_rollouts_once_and_agree(pool, tmp_path, fold0):
    tasks = tuple(next(t for t in fold0.test if t.startswith(p)) for p in ("00000", "00002"))
    config = EvalConfig(candidates=200, tasks=tasks)
    reached = PoolCalls(pool)
    remembering = RememberingSimulator(reached)
    first = evaluate(LastFrameRed(), config, remembering, tmp_path / "a", progress=False)
    rollouts = reached.calls.count("rollouts")
    second = evaluate(LastFrameRed(), config, remembering, tmp_path / "b", progress=False)
    assert rollouts >= 1 and reached.calls.count("rollouts") == rollouts
    plain = evaluate(LastFrameRed(), config, pool, tmp_path / "c", progress=False)
    assert first["tasks"] == second["tasks"] == plain["tasks"]
    assert first["auccess"] == plain["auccess"]
