"""PHYRE facts that need no simulator: the scene, the tiers' task ids and
their standard action lists.

PHYRE's two main tiers are ``ball`` (PHYRE-B: one red ball, actions
(x, y, radius), templates 00000-00024) and ``two_balls`` (PHYRE-2B: two red
balls, actions (x1, y1, r1, x2, y2, r2), templates 00100-00124). A task's
template names its tier.

This module sits below both ``lfid.tasks`` (folds, which need the simulator
once) and ``lfid.sim.pool`` (which validates task ids against these), so
neither imports the other. Each tier's 2500 task ids ship with the package
(``ball_task_ids.txt``, ``two_balls_task_ids.txt``: the union of
``phyre.get_fold``'s splits for the tier); ``tests/test_tasks.py`` pins them
to phyre's own.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from lfid.errors import LfidError

STANDARD_ACTION_SEED = 42
SCENE_SIZE = 256
# phyre.action_mappers.BallScaler: radius = 2 + a2 * (256 // 8 - 2) pixels.
MIN_RADIUS, MAX_RADIUS = 2, SCENE_SIZE // 8
BALL, TWO_BALLS = "ball", "two_balls"
TIERS = (BALL, TWO_BALLS)
# Numbers per action: (x, y, radius) per red ball.
ACTION_DIMS = {BALL: 3, TWO_BALLS: 6}
# The first template of each tier (25 templates each).
FIRST_TEMPLATE = {BALL: 0, TWO_BALLS: 100}
TASK_IDS_FILES = {tier: Path(__file__).with_name(f"{tier}_task_ids.txt") for tier in TIERS}


def template_of(task_id: str) -> str:
    """'00012:345' -> '00012'."""
    return task_id.split(":")[0]


def check_tier(tier: str) -> str:
    if tier not in TIERS:
        raise LfidError(f"Unknown action tier {tier!r}; choose one of {', '.join(TIERS)}.")
    return tier


def tier_of(task_id: str) -> str:
    """The tier of a task, from its template: 00000-00024 ball, 00100-00124 two_balls."""
    try:
        template = int(template_of(task_id))
    except ValueError:
        raise LfidError(f"Task id {task_id!r} is not of the form '00000:001' (template:task).") \
            from None
    return TWO_BALLS if template >= FIRST_TEMPLATE[TWO_BALLS] else BALL


def tier_of_tasks(task_ids) -> str:
    """The one tier of ``task_ids``; an error names a mix (one action list per call)."""
    tiers = {tier_of(t) for t in task_ids}
    if len(tiers) > 1:
        raise LfidError("These tasks mix the ball and two_balls tiers, whose actions differ; "
                        "give the tasks of one tier at a time.")
    return tiers.pop() if tiers else BALL


@lru_cache(maxsize=None)
def task_ids_of(tier: str) -> tuple:
    """All 2500 task ids of ``tier`` (25 templates x 100), sorted."""
    return tuple(sorted(TASK_IDS_FILES[check_tier(tier)].read_text().split()))


def ball_task_ids() -> tuple:
    """All 2500 PHYRE-B task ids, sorted."""
    return task_ids_of(BALL)


def _inside(block: np.ndarray) -> tuple:
    """Ball centres and radii in scene pixels of (n, 3) actions, and whether
    each ball lies inside the scene: phyre's BallScaler and _is_inside_scene,
    in the same float64 arithmetic."""
    x = block[:, 0] * (SCENE_SIZE - 1)
    y = block[:, 1] * (SCENE_SIZE - 1)
    r = block[:, 2] * (MAX_RADIUS - MIN_RADIUS) + MIN_RADIUS
    return x, y, r, (r <= x) & (x <= SCENE_SIZE - r) & (r <= y) & (y <= SCENE_SIZE - r)


def valid_in_the_empty_scene(block: np.ndarray) -> np.ndarray:
    """bool (n,): which actions (n, 3 or 6) phyre's action mapper accepts:
    every ball inside the scene and, for two balls, at least 1 pixel apart
    (``TwoBallsActionMapper``: distance >= r1 + r2 + 1)."""
    x1, y1, r1, ok = _inside(block[:, :3])
    if block.shape[1] == ACTION_DIMS[TWO_BALLS]:
        x2, y2, r2, ok2 = _inside(block[:, 3:])
        apart = ((x1 - x2) ** 2 + (y1 - y2) ** 2) ** 0.5 >= r1 + r2 + 1
        ok = ok & ok2 & apart
    return ok


def standard_actions(count: int, seed: int = STANDARD_ACTION_SEED, tier: str = BALL) -> np.ndarray:
    """float32 (count, 3) or (count, 6): the first ``count`` actions of the
    tier's standard list.

    phyre samples ``rng.uniform(size=dims)`` from ``RandomState(seed)`` until
    its action mapper accepts the action, and its 100k cache stores the
    float32 cast. Drawing blocks of such rows consumes the same stream, so
    filtering blocks gives the identical list, vectorised.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise LfidError(f"The action count must be a non-negative integer, got {count!r}.")
    dims = ACTION_DIMS[check_tier(tier)]
    rng = np.random.RandomState(seed)
    kept, have = [], 0
    while have < count:
        block = rng.uniform(size=(max(1024, int((count - have) * 1.3)), dims))
        inside = valid_in_the_empty_scene(block)
        kept.append(block[inside])
        have += int(inside.sum())
    return np.concatenate(kept)[:count].astype(np.float32)


def actions_sha256(actions: np.ndarray) -> str:
    """The SHA-256 of an action list's float32 bytes: what a status cache's
    manifest and lfid's shipped statuses record of the actions they hold."""
    return hashlib.sha256(np.ascontiguousarray(actions, np.float32).tobytes()).hexdigest()
