"""AUCCESS pinned by hand-computed values and by phyre.Evaluator itself."""

from __future__ import annotations

import numpy as np
import pytest

from lfid.metrics import TaskRecord, attempt_weights, auccess, auccess_by_group


@pytest.mark.parametrize("record, expected", [
    (TaskRecord(1, True), 100.0),
    (TaskRecord(2, True), 84.98),
    (TaskRecord(100, True), 0.2156),
    (TaskRecord(100, False), 0.0),
    (TaskRecord(37, False), 0.0),
])
def test_single_task_values(record, expected):
    assert auccess([record]) == pytest.approx(expected, abs=5e-3)


def test_weights_and_averaging():
    w = attempt_weights()
    assert w.shape == (100,) and w[0] == pytest.approx(np.log(2))
    assert w.sum() == pytest.approx(np.log(101))
    # Two tasks, one solved at once, one never: the mean of 100 and 0.
    assert auccess([TaskRecord(1, True), TaskRecord(100, False)]) == pytest.approx(50.0)
    groups = auccess_by_group({"00000:001": TaskRecord(1, True), "00001:002": TaskRecord(4, False)},
                              lambda t: t[:5])
    assert groups == {"00000": 100.0, "00001": 0.0}


def test_bad_records_are_refused():
    with pytest.raises(ValueError):
        TaskRecord(101, False)
    with pytest.raises(ValueError):
        TaskRecord(0, True)
    with pytest.raises(ValueError):
        auccess([])


def test_equals_phyre_evaluator_on_random_records(phyre_direct):
    """Random per-task attempt sequences (invalid attempts included, which
    phyre ignores), scored by phyre.Evaluator and by our records."""
    rng = np.random.RandomState(7)
    runs, ours = [], []
    for _ in range(25):
        num_tasks = int(rng.randint(1, 30))
        task_ids = [f"{i:05d}:000" for i in range(num_tasks)]
        sequences, records = [], []
        for task_index in range(num_tasks):
            solve_at = int(rng.randint(1, 140))  # > 100: never solved
            valid, sequence = 0, []
            while valid < min(solve_at, 100):
                if rng.rand() < 0.3:
                    sequence.append([task_index, 0])  # invalid: costs no attempt
                    continue
                valid += 1
                sequence.append([task_index, 1 if valid == solve_at else -1])
            sequences.append(sequence[::-1])
            records.append(TaskRecord(valid, solve_at <= 100))
        log = []  # tasks interleaved at random, each task's attempts in order
        while any(sequences):
            open_tasks = [s for s in sequences if s]
            log.append(open_tasks[rng.randint(len(open_tasks))].pop())
        runs.append({"task_ids": task_ids, "log": log})
        ours.append(auccess(records))
    truth = phyre_direct(evaluator_runs=runs)["auccess"]
    np.testing.assert_allclose(np.array(ours) / 100, truth, rtol=0, atol=1e-12)
