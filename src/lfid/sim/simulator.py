"""What every simulator backend offers: the ``Simulator`` protocol.

The local pool (``lfid.sim.pool.SimulatorPool``: worker processes on this
machine) and the Ray pool (``lfid.sim.ray_pool.RaySimulatorPool``: actors
across a cluster) give the same results, value for value and in order, for
the same calls, so every stage (status cache, datasets, evaluation, heat
maps) takes a ``Simulator`` and never asks which one it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Protocol, Sequence, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class FirstFrames:
    """First frames of (task, action) pairs, with the red ball drawn in.

    frames: uint8 (N, 256, 256) colour indices, row 0 at the bottom of the
        scene; all zeros where the action is invalid.
    valid: bool (N,), False where PHYRE calls the action INVALID_INPUT.
    """

    frames: np.ndarray
    valid: np.ndarray

    def take(self, rows: np.ndarray) -> "FirstFrames":
        """The pairs at ``rows`` (int indices), in that order."""
        return FirstFrames(self.frames[rows], self.valid[rows])


@dataclass(frozen=True)
class Rollouts:
    """Simulated rollouts of (task, action) pairs.

    statuses: int8 (N,), -1 unsolved, 0 invalid, 1 solved, 2 not known (a
        truncated rollout that had not solved by its last frame).
    frames: N uint8 arrays (T_i, 256, 256), one frame every ``stride`` steps
        (stride 60 = one per simulated second) from the first; T_i = 0 for an
        invalid action. Unsolved runs give 17 frames at stride 60, solved 6-17
        (median 11 over 204 solved actions of 111 tasks).
    """

    statuses: np.ndarray
    frames: list

    def take(self, rows: np.ndarray) -> "Rollouts":
        """The pairs at ``rows`` (int indices), in that order."""
        return Rollouts(self.statuses[rows], [self.frames[i] for i in rows])


@runtime_checkable
class Simulator(Protocol):
    """PHYRE's ball and two_balls tiers as a service. Pairs are (task id,
    action) with actions float (N, 3) in [0, 1] for ball-tier tasks and (N, 6)
    for two-ball tasks (one tier a call); every call checks them before sending.

    num_workers: how many simulations run at once (processes or actors).
    """

    num_workers: int

    def versions(self) -> dict:
        """python, phyre and numpy versions of the simulator environment."""

    def templates(self, task_ids: Sequence[str]) -> list:
        """The template id of each task (validates the ids)."""

    def statuses(self, task_ids: Sequence[str], actions) -> np.ndarray:
        """int8 (N,) statuses: -1 unsolved, 0 invalid, 1 solved."""

    def first_frames(self, task_ids: Sequence[str], actions,
                     resolution: Optional[int] = None) -> FirstFrames:
        """First frames with the red ball drawn in, downsampled to ``resolution``."""

    def rollouts(self, task_ids: Sequence[str], actions, stride: int = 60,
                 max_frames: Optional[int] = None, resolution: Optional[int] = None,
                 truncate: bool = False) -> Rollouts:
        """Statuses and frames every ``stride`` steps (60 = 1 s)."""

    def initial_scenes(self, task_ids: Sequence[str]) -> np.ndarray:
        """uint8 (N, 256, 256) initial scenes (no ball)."""

    def phyre_official_cache(self, folder: Path, task_ids: Sequence[str],
                             count: int) -> tuple:
        """(actions (count, 3 or 6), int8 statuses (len(task_ids), count)) from phyre's 100k cache."""

    def release(self) -> None:
        """Give back what the backend holds of a scheduler's resources (the
        Ray pool's actors, so that training tasks get their CPUs); the next
        call takes them again. The local pool has nothing to give back."""

    def close(self) -> None:
        """Stop every simulator; the backend cannot be used afterwards."""
