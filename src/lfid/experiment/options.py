"""How an experiment runs: one options object (``ExperimentOptions``),
validated on creation, that ``run_experiment`` takes and that ``lfid
experiment`` builds from its flags, from a YAML file of them
(``--options FILE``), or both (a flag over the file's value).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from lfid.errors import LfidError
from lfid.files import read_yaml
from lfid.experiment.spec import HOLDOUTS, SHORT, setup_names
from lfid.tasks import EVAL_SETUPS, FOLDS
from lfid.validate import dataclass_from_json

# A YAML file of options is a few lines; anything larger is not one.
MAX_OPTIONS_BYTES = 64 * 1024


@dataclass(frozen=True)
class SlurmSettings:
    """Where and how submitit submits (``SubmititExecutor``).

    folder: where submitit keeps each job's pickles and logs (default
        <home>/slurm).
    cluster: "slurm", "local" (subprocesses here, for a try-out), "debug"
        (in this process), or None for submitit's choice (slurm where sbatch
        exists).
    partition: Slurm's partition (None: the cluster's default).
    account: Slurm's account.
    extra: more ``slurm_*`` parameters of submitit's AutoExecutor, for
        example {"slurm_qos": "high"}.
    """

    folder: Optional[str] = None
    cluster: Optional[str] = None
    partition: Optional[str] = None
    account: Optional[str] = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.cluster not in (None, "slurm", "local", "debug"):
            raise LfidError(f"Slurm settings: cluster must be slurm, local or debug, "
                            f"got {self.cluster!r}.")
        for key in self.extra:
            if not str(key).startswith("slurm_"):
                raise LfidError(f"Slurm settings: extra parameters are submitit's slurm_* ones, "
                                f"got {key!r}.")


@dataclass(frozen=True)
class ExperimentOptions:
    """How ``run_experiment`` runs an experiment.

    setups: the eval setups to run (within, cross, 2b-within, 2b-cross or
        phyre's names); None: the experiment file's.
    folds: the folds to run; None: the scale's (paper: all ten), else the file's.
    cells: the ids of the cells to run (a seeded cell's id runs all its
        seeds, ``ID-s1`` one of them), with the predictor cells that serial
        AD needs; None: every cell. The record keeps the others' rows.
    holdout: "test", or "dev" to tune a recipe: cells train on the fold's
        train split and are tested on its dev split (the test split is not
        touched), and the record goes to <name>-<scale>-dev.
    dry_run: list the stages that would run and their costs; write nothing.
    progress: progress bars on long stages.
    status_root: where status caches live; None: the cache folder's status/.
    pretrained: model family -> weights source for every cell of that family
        (hub, none, or a file or folder).
    compile: torch.compile every trained cell.
    ray: train the cells as Ray tasks (RayExecutor); the pool should be a
        RaySimulatorPool, so that the simulation stages use the cluster too.
    slurm: train the cells as Slurm jobs through submitit (SubmititExecutor).
    gpus_per_cell: GPUs each Ray or Slurm job asks for, over the scale's resources.
    train_processes: train the cells in this many processes of this machine
        side by side, on cores // N torch threads each (ProcessExecutor);
        1: one after the other in this process, on every core.
    """

    setups: Optional[tuple] = None
    folds: Optional[tuple] = None
    cells: Optional[tuple] = None
    holdout: str = "test"
    dry_run: bool = False
    progress: bool = True
    status_root: Optional[str] = None
    pretrained: dict = field(default_factory=dict)
    compile: bool = False
    ray: bool = False
    slurm: Optional[SlurmSettings] = None
    gpus_per_cell: Optional[int] = None
    train_processes: int = 1

    def __post_init__(self):
        if self.setups is not None:
            object.__setattr__(self, "setups", setup_names(self.setups))
            unknown = [s for s in self.setups if s not in EVAL_SETUPS]
            if unknown or not self.setups:
                raise LfidError(f"Experiment options: setups are some of "
                                f"{', '.join(SHORT.values())}, got {unknown or 'none'}.")
        if self.folds is not None:
            folds = tuple(self.folds)
            bad = [f for f in folds if isinstance(f, bool) or f not in FOLDS]
            if not folds or bad:
                raise LfidError(f"Experiment options: fold {bad[0] if bad else None!r:.20} is "
                                f"not 0..9.")
            object.__setattr__(self, "folds", folds)
        if self.cells is not None:
            cells = tuple(self.cells) if isinstance(self.cells, (list, tuple)) else ()
            if not cells or not all(isinstance(c, str) and c for c in cells):
                raise LfidError(f"Experiment options: cells is a list of cell ids, got "
                                f"{self.cells!r:.60}.")
            object.__setattr__(self, "cells", cells)
        if self.holdout not in HOLDOUTS:
            raise LfidError(f"Experiment options: holdout is one of {', '.join(HOLDOUTS)}, "
                            f"got {self.holdout!r}.")
        if self.gpus_per_cell is not None and (isinstance(self.gpus_per_cell, bool) or
                                               not isinstance(self.gpus_per_cell, int) or
                                               self.gpus_per_cell < 0):
            raise LfidError(f"Experiment options: gpus_per_cell is a non-negative integer, "
                            f"got {self.gpus_per_cell!r}.")
        if self.ray and self.slurm is not None:
            raise LfidError("Choose one of Ray and Slurm to run an experiment on.")
        if (isinstance(self.train_processes, bool) or not isinstance(self.train_processes, int)
                or not 1 <= self.train_processes <= 64):
            raise LfidError(f"Experiment options: train_processes is an integer from 1 to 64, "
                            f"got {self.train_processes!r:.20}.")
        if self.train_processes > 1 and (self.ray or self.slurm is not None):
            raise LfidError("train_processes trains side by side on this machine; Ray and "
                            "Slurm place the trainings themselves: choose one.")
        if isinstance(self.slurm, dict):  # from a YAML file: its own fields, checked
            object.__setattr__(self, "slurm", dataclass_from_json(
                SlurmSettings, self.slurm, "the options' slurm settings"))
        if self.slurm is not None and not isinstance(self.slurm, SlurmSettings):
            raise LfidError(f"Experiment options: slurm is a mapping of Slurm settings "
                            f"(partition, account, ...), got {self.slurm!r:.60}.")
        if not isinstance(self.pretrained, dict):
            raise LfidError(f"Experiment options: pretrained maps a model family to a weights "
                            f"source, got {self.pretrained!r:.60}.")
        bad = [k for k, v in self.pretrained.items()
               if not isinstance(k, str) or not isinstance(v, (str, type(None)))]
        if bad:
            raise LfidError(f"Experiment options: pretrained maps a model family to a weights "
                            f"source (a string, or null for none); {bad[0]!r} does not.")

    def overridden(self, **given) -> "ExperimentOptions":
        """These options with the values given (None: keep this one)."""
        return replace(self, **{k: v for k, v in given.items() if v is not None})


def load_options(path: Path) -> ExperimentOptions:
    """ExperimentOptions from a YAML file of its fields, checked before
    anything runs: a mapping, no unknown key, each value of its field's type."""
    data = read_yaml(path, MAX_OPTIONS_BYTES, "options file")
    return dataclass_from_json(ExperimentOptions, data if data is not None else {}, str(path))
