"""PHYRE-B facts that need no simulator: the scene, the ball-tier task ids
and the standard action list.

This module sits below both ``lfid.tasks`` (folds, which need the simulator
once) and ``lfid.sim.pool`` (which validates task ids against these), so
neither imports the other. The 2500 task ids ship with the package
(``ball_task_ids.txt``, the union of ``phyre.get_fold``'s splits for the ball
tier); ``tests/test_tasks.py`` pins them to phyre's own.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from lfid.errors import LfidError

STANDARD_ACTION_SEED = 42
SCENE_SIZE = 256
# phyre.action_mappers.BallScaler: radius = 2 + a2 * (256 // 8 - 2) pixels.
MIN_RADIUS, MAX_RADIUS = 2, SCENE_SIZE // 8
TASK_IDS_FILE = Path(__file__).with_name("ball_task_ids.txt")


def template_of(task_id: str) -> str:
    """'00012:345' -> '00012'."""
    return task_id.split(":")[0]


@lru_cache(maxsize=1)
def ball_task_ids() -> tuple:
    """All 2500 PHYRE-B task ids (25 templates x 100), sorted."""
    return tuple(sorted(TASK_IDS_FILE.read_text().split()))


def standard_actions(count: int, seed: int = STANDARD_ACTION_SEED) -> np.ndarray:
    """float32 (count, 3): the first ``count`` actions of PHYRE's standard list.

    phyre samples ``rng.uniform(size=3)`` from ``RandomState(seed)`` until the
    ball lies inside the scene (radius <= x, y <= 256 - radius, in pixels), and
    its 100k cache stores the float32 cast. Drawing blocks of triples consumes
    the same stream, so filtering blocks gives the identical list, vectorised.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise LfidError(f"The action count must be a non-negative integer, got {count!r}.")
    rng = np.random.RandomState(seed)
    kept, have = [], 0
    while have < count:
        block = rng.uniform(size=(max(1024, int((count - have) * 1.3)), 3))
        # Same float64 arithmetic as phyre's BallScaler and _is_inside_scene.
        x = block[:, 0] * (SCENE_SIZE - 1)
        y = block[:, 1] * (SCENE_SIZE - 1)
        r = block[:, 2] * (MAX_RADIUS - MIN_RADIUS) + MIN_RADIUS
        inside = (r <= x) & (x <= SCENE_SIZE - r) & (r <= y) & (y <= SCENE_SIZE - r)
        kept.append(block[inside])
        have += int(inside.sum())
    return np.concatenate(kept)[:count].astype(np.float32)
