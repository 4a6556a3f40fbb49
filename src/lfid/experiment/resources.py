"""What one stage asks of the machine that runs it, and the picklable job an
executor can send elsewhere (a Ray task, a Slurm job through submitit).

The plan sets a training stage's resources from its scale
(``Scale.train_resources``); the executors read them from the stage, never
from a scale's name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from lfid.errors import LfidError


@dataclass(frozen=True)
class Resources:
    """gpus: GPUs on one node (a run trains with DDP over them); cpus: cores
    (torch's thread count in a job that runs elsewhere); memory_gb: host
    memory; hours: the wall-clock limit a scheduler sets."""

    gpus: int = 0
    cpus: int = 1
    memory_gb: float = 8.0
    hours: float = 4.0

    def __post_init__(self):
        for name in ("gpus", "cpus"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise LfidError(f"Resources: {name} must be a non-negative integer, "
                                f"got {value!r}.")
        if self.cpus < 1:
            raise LfidError(f"Resources: cpus must be at least 1, got {self.cpus}.")
        for name in ("memory_gb", "hours"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise LfidError(f"Resources: {name} must be a positive number, got {value!r}.")


@dataclass(frozen=True)
class Job:
    """A stage's work as a call that needs no simulator, for an executor
    that runs it in another process or on another node.

    function: a module-level function (picklable by reference); args: plain
    data (JSON-like) it is called with; resources: what the job asks for;
    weight: its work relative to other jobs', for an executor that starts
    the longest first.
    """

    function: Callable
    args: tuple
    resources: Resources
    weight: float = 1.0


def run_job(job: Job):
    """Run ``job`` in this process on its CPU count (a Slurm job's cores are
    its ``cpus``: torch would otherwise take the whole node's)."""
    import torch

    torch.set_num_threads(job.resources.cpus)
    return job.function(*job.args)
