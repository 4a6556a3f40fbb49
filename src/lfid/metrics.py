"""AUCCESS, PHYRE's metric, from per-task attempt records.

With s_k the share of tasks solved within k valid attempts and
w_k = ln(k + 1) - ln(k), AUCCESS = sum_{k=1..100} w_k s_k / sum_k w_k. A task
solved at attempt a therefore adds sum_{k=a..100} w_k / sum_k w_k: 1.0 at
attempt 1, 0.8498 at attempt 2, 0 when never solved within 100. Equal to
``phyre.Evaluator.get_auccess()`` (pinned by a test); reported in percent.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Optional

import numpy as np

MAX_ATTEMPTS = 100


@dataclass(frozen=True)
class TaskRecord:
    """How one task went: ``attempts`` valid attempts were made (invalid
    actions cost none) and the last one solved it when ``solved``."""

    attempts: int
    solved: bool

    def __post_init__(self):
        if not 0 <= self.attempts <= MAX_ATTEMPTS:
            raise ValueError(f"attempts must be in [0, {MAX_ATTEMPTS}], got {self.attempts}")
        if self.solved and self.attempts < 1:
            raise ValueError("a solved task needs at least one attempt")

    @property
    def solved_at(self) -> Optional[int]:
        return self.attempts if self.solved else None

    def to_json(self) -> dict:
        return {"attempts": self.attempts, "solved": self.solved}

    @classmethod
    def from_json(cls, data: Mapping) -> "TaskRecord":
        return cls(attempts=int(data["attempts"]), solved=bool(data["solved"]))


def attempt_weights() -> np.ndarray:
    """float64 (100,): w_k = ln(k + 1) - ln(k) for k = 1..100."""
    k = np.arange(1, MAX_ATTEMPTS + 1, dtype=np.float64)
    return np.log(k + 1) - np.log(k)


def task_credit(solved_at: Optional[int]) -> float:
    """What one task adds to AUCCESS (fraction, before averaging over tasks)."""
    if solved_at is None or solved_at > MAX_ATTEMPTS:
        return 0.0
    weights = attempt_weights()
    return float(weights[solved_at - 1:].sum() / weights.sum())


def auccess(records: Iterable[TaskRecord]) -> float:
    """AUCCESS in percent over the given tasks (each task counts once)."""
    records = list(records)
    if not records:
        raise ValueError("AUCCESS needs at least one task")
    return 100.0 * sum(task_credit(r.solved_at) for r in records) / len(records)


def auccess_by_group(records: Mapping[str, TaskRecord], group_of) -> dict:
    """{group: AUCCESS in percent} with ``group_of(task_id)`` naming each group."""
    groups: dict = {}
    for task_id, record in records.items():
        groups.setdefault(group_of(task_id), []).append(record)
    return {group: auccess(rows) for group, rows in sorted(groups.items())}
