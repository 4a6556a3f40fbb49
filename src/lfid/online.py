"""Online agents: scorers that learn from the attempts they make on the test tasks.

PHYRE's online agents (its agents/offline_agents.py, ``MemoizeAgent._eval``
and ``DQNAgent.real_eval``) walk the test tasks one after another. On each
task they rank the candidates with what they know now, attempt them in that
order until 100 valid attempts are made (also after a success: the attempts
past it are still data), and only then learn from that task's attempts:
MEM-O weighs each attempted action's outcome into its success rate, DQN-O
fine-tunes its network on them. So the next task is ranked by an agent that
has seen every earlier task's attempts and nothing else.

``evaluate_online`` is that loop. An online scorer is a ``Scorer`` with
``online = True`` and ``observe``; it is handed each task's attempts, in the
order they were made, once the task ends, and it never sees a status it did
not attempt (the simulations that run ahead of the walk, to keep the pool's
workers busy, stay with the evaluator). Each task's attempts are written to
the progress file, so an interrupted evaluation replays them through
``observe`` on the way back and goes on from the same state.

AUCCESS counts the valid attempts up to the first success, as for any agent.
"""

from __future__ import annotations

from typing import Callable, Optional, Protocol, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.metrics import MAX_ATTEMPTS, TaskRecord
from lfid.progress import progress_bar
from lfid.sim.protocol import UNKNOWN_STATUS
from lfid.sim.simulator import Simulator
from lfid.stopping import StopRequest

# Candidates of the open task simulated per pool call: a few past the walk's
# position, so the workers run side by side; their statuses are shown to the
# scorer only once the walk reaches them.
AHEAD = 16


class OnlineScorer(Protocol):
    """A ``lfid.evaluate.Scorer`` that learns during evaluation."""

    online: bool  # True

    def observe(self, pool: Simulator, task_id: str, candidate_indices: np.ndarray,
                actions: np.ndarray, statuses: np.ndarray) -> None:
        """Learn from one finished task's attempts, in the order they were made:
        candidate_indices int (n,), actions float32 (n, D), statuses int8 (n,)
        (1 solved, -1 not solved, 0 invalid: invalid ones cost no attempt)."""


def is_online(scorer) -> bool:
    return bool(getattr(scorer, "online", False))


def walk_task(order: np.ndarray, known: np.ndarray, simulate: Callable[[np.ndarray], np.ndarray]
              ) -> tuple:
    """Attempt a task's candidates in ``order`` until MAX_ATTEMPTS valid ones
    or the order's end: (TaskRecord, attempted int (n,), their statuses int8
    (n,), simulations).

    known: int8 (K,) statuses that scoring revealed (UNKNOWN elsewhere);
    simulate(indices) returns the statuses of candidates it is given.
    """
    known = known.copy()
    attempted, valid, solved_at, position, simulations = [], 0, None, 0, 0
    while valid < MAX_ATTEMPTS and position < len(order):
        ahead = order[position:position + AHEAD]
        unknown = ahead[known[ahead] == UNKNOWN_STATUS]
        if len(unknown):
            known[unknown] = simulate(unknown)
            simulations += len(unknown)
        for index in ahead:
            if valid == MAX_ATTEMPTS:
                break
            attempted.append(int(index))
            position += 1
            if known[index] != 0:
                valid += 1
                if known[index] == 1 and solved_at is None:
                    solved_at = valid
    record = TaskRecord(solved_at, True) if solved_at is not None else TaskRecord(valid, False)
    indices = np.array(attempted, dtype=np.int64)
    return record, indices, known[indices].astype(np.int8), simulations


def evaluate_online(scorer, tasks: Sequence[str], candidates: np.ndarray, pool: Simulator,
                    done: dict, rank: Callable, on_finished: Callable, progress: bool = True,
                    stop: Optional[StopRequest] = None) -> None:
    """Walk ``tasks`` in order with an online scorer: rank the task's
    candidates (``rank(task_id)`` -> (order int (K,), statuses that scoring
    revealed int8 (K,)), as the scorer stands now), attempt them
    (``walk_task``), hand the attempts to
    ``scorer.observe``, then call ``on_finished(task_id, TaskRecord,
    simulations, attempted, statuses)``.

    done: progress rows of tasks finished by an interrupted run (each with
    its ``attempted`` [[candidate index, status], ...]); they are replayed
    through ``observe`` in their place in the order, not evaluated again.
    """
    with progress_bar(total=len(tasks), desc=f"online ({scorer.name})", unit="task",
                      disable=not progress) as bar:
        for task_id in tasks:
            if stop is not None:
                stop.check()
            if task_id in done:
                attempted, statuses = replayed_attempts(done[task_id], len(candidates))
                scorer.observe(pool, task_id, attempted, candidates[attempted], statuses)
                bar.update()
                continue
            order, revealed = rank(task_id)

            def simulate(indices, task_id=task_id):
                return pool.statuses([task_id] * len(indices), candidates[indices])

            record, attempted, statuses, simulations = walk_task(order, revealed, simulate)
            scorer.observe(pool, task_id, attempted, candidates[attempted], statuses)
            on_finished(task_id, record, simulations, attempted, statuses)
            bar.update()


def attempts_json(attempted: np.ndarray, statuses: np.ndarray) -> list:
    """A progress row's ``attempted``: [[candidate index, status], ...] in order."""
    return [[int(i), int(s)] for i, s in zip(attempted, statuses)]


def replayed_attempts(row: dict, num_candidates: int) -> tuple:
    """(int (n,), int8 (n,)) from a progress row written by an online run,
    checked: the row is read back from disk, so it is data."""
    pairs = row.get("attempted")
    if not isinstance(pairs, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(v, int) for v in p)
            and 0 <= p[0] < num_candidates and p[1] in (-1, 0, 1) for p in pairs):
        raise LfidError(f"The progress of task {row.get('task')!r} has no readable attempts; "
                        f"delete that evaluation's folder to run it again.")
    pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1].astype(np.int8)
