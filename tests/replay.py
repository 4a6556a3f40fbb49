"""The protocol replayed by hand, for tests that pin evaluate() to it: walk a
task's candidate statuses in the scorer's order, skip invalid ones, stop at
the first success or the 100th valid attempt."""

from __future__ import annotations

import numpy as np


def walk(statuses_in_order: np.ndarray) -> tuple:
    """(attempts, solved) of one task whose candidates have these statuses in
    the order they are tried."""
    valid = np.asarray(statuses_in_order)[np.asarray(statuses_in_order) != 0][:100]
    solved = bool((valid == 1).any())
    return (int(np.argmax(valid == 1)) + 1 if solved else len(valid)), solved
