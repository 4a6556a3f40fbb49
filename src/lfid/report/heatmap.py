"""P(success | action) heat maps, as in the paper's heat-map figure.

For a task, the first N standard actions are drawn at their ball positions in
scene pixels (x = a0 * 255, y = a1 * 255, origin at the bottom left, the way
PHYRE places the ball): the ground truth (which of them solve the task) beside
a trained model's prediction (the actions it gives a likelihood above a
threshold, 0.8 as in the paper).

The two-ball tier (PHYRE-2B) has no such view: its actions place two balls
(six numbers), which one map of ball positions cannot show, so its tasks
are refused with that reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.evaluate import MAPPABLE_NEEDS, fetch_inputs
from lfid.report.figures import save_figure
from lfid.sim.frames import to_rgb
from lfid.sim.simulator import Simulator
from lfid.errors import LfidError
from lfid.tasks import BALL, standard_actions, tier_of

SCENE_PIXELS = 255  # phyre's BallScaler: x = a0 * (256 - 1), y = a1 * (256 - 1)


def ball_positions(actions: np.ndarray) -> np.ndarray:
    """float (N, 2) ball centres (x, y) in scene pixels, origin bottom left."""
    return np.asarray(actions, np.float64)[:, :2] * SCENE_PIXELS


@dataclass
class TaskMap:
    """Everything one task's pair of panels shows."""

    task_id: str
    scene: np.ndarray          # uint8 (256, 256) initial scene, row 0 at the bottom
    positions: np.ndarray      # (N, 2) ball centres in scene pixels
    statuses: np.ndarray       # int8 (N,)
    likelihood: Optional[np.ndarray] = None  # float (N,) model P(solved), NaN where invalid


def task_map(task_id: str, pool: Simulator, scorer=None, num_actions: int = 10_000) -> TaskMap:
    """Ground truth (simulated) and, with ``scorer`` (a ModelScorer of first
    frames or scenes), its predicted likelihood for the first ``num_actions``."""
    if tier_of(task_id) != BALL:
        raise LfidError(f"Task {task_id} is of the two-ball tier, which has no heat map: its "
                        f"actions place two balls, which one map of ball positions cannot show.")
    actions = standard_actions(num_actions)
    task_ids = [task_id] * num_actions
    statuses = pool.statuses(task_ids, actions)
    likelihood = None
    if scorer is not None:
        if scorer.needs not in MAPPABLE_NEEDS:
            raise LfidError("Heat maps show models that score single actions without rollouts "
                            "(LfI, AD and DQN runs).")
        # Only the valid actions are drawn, so only they are rendered and scored.
        valid = np.flatnonzero(statuses != 0)
        likelihood = np.full(num_actions, np.nan)
        if len(valid):
            ids = [task_id] * len(valid)
            logits = scorer.score(ids, valid, actions[valid],
                                  fetch_inputs(pool, scorer, ids, actions[valid]))
            likelihood[valid] = 1.0 / (1.0 + np.exp(-np.asarray(logits, np.float64)))
    return TaskMap(task_id, pool.initial_scenes([task_id])[0], ball_positions(actions), statuses,
                   likelihood)


def write_heatmaps(maps: Sequence[TaskMap], out_png: Path, threshold: float = 0.8,
                   title: str = "") -> Path:
    """One row per task: the scene with the solving actions (truth, red), and
    the model's P(success) for every valid action (blue shades over the
    task's 1st-99th percentile) with those above ``threshold`` in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = 2 if any(m.likelihood is not None for m in maps) else 1
    figure, axes = plt.subplots(len(maps), columns, figsize=(3.2 * columns, 3.2 * len(maps)),
                                squeeze=False)
    for row, item in enumerate(maps):
        panels = [("solved (truth):", item.statuses == 1)]
        if columns == 2:
            predicted = np.nan_to_num(item.likelihood, nan=0.0) > threshold
            panels.append((f"model P(success); P > {threshold:g} (red):", predicted))
        for col, (name, chosen) in enumerate(panels):
            axis = axes[row, col]
            # origin="lower": row 0 of the scene at the bottom, like the ball's y.
            axis.imshow(to_rgb(item.scene), origin="lower", extent=(0, 256, 0, 256),
                        interpolation="nearest", alpha=0.45)
            valid = item.statuses != 0
            if col == 0:
                axis.scatter(*item.positions[valid].T, s=1, c="#bbbbbb", linewidths=0)
            else:
                # The whole predicted map, its shades spread over this task's
                # 1st-99th percentile: the ranking is what AUCCESS scores, and a
                # model that is rarely sure (a tiny CPU one) still shows it.
                values = item.likelihood[valid]
                low, high = np.percentile(values, [1, 99])
                shown = axis.scatter(*item.positions[valid].T, s=1, c=values, cmap="Blues",
                                     vmin=low, vmax=max(high, low + 1e-6), linewidths=0)
                figure.colorbar(shown, ax=axis, fraction=0.046, pad=0.02).ax.tick_params(
                    labelsize=5)
            axis.scatter(*item.positions[chosen].T, s=3, c="#d62728", linewidths=0)
            axis.set_xlim(0, 256)
            axis.set_ylim(0, 256)
            axis.set_xticks([0, 128, 256])
            axis.set_yticks([0, 128, 256])
            axis.tick_params(labelsize=6)
            axis.set_title(f"{item.task_id}: {name} {int(chosen.sum())} of "
                           f"{int(valid.sum())} valid", fontsize=7)
    return save_figure(figure, title or "ball positions (x, y in scene pixels) of the first "
                       f"{len(maps[0].statuses)} standard actions", out_png)
