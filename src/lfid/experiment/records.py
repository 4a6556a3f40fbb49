"""The experiment's record: one typed ``CellRecord`` per cell, setup and
fold, in ``<home>/experiments/<name>-<scale>/record.json``, which is all that
``lfid report`` reads.

The record is rewritten after each finished cell, under its lock and merged
with what another driver of the same experiment wrote meanwhile.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable, Optional

from lfid.errors import LfidError
from lfid.experiment.spec import HOLDOUTS, Experiment, Scale, applies_families
from lfid.files import read_json, write_json_atomic
from lfid.locks import claim
from lfid.version import code_version

RECORD = "record.json"


def record_file(path) -> Path:
    """The record at ``path``: the path itself, or the record.json inside it
    where it is a record's folder (an experiment's, or an `lfid archive`)."""
    path = Path(path)
    return path / RECORD if path.is_dir() and (path / RECORD).is_file() else path


@dataclass(frozen=True)
class CellRecord:
    """What one cell gave on one setup and fold.

    eval: the evaluation's folder and its AUCCESS, tasks, solved count,
        candidates, simulations per task, seconds and per-template AUCCESS
        (absent for a cell that is not evaluated, PredRNN alone).
    run, train_data: the run and training dataset folders (trained cells).
    train_seconds, test: the run's training time and its test-split losses.
    resolution, train_tasks: the training data's frame size and task count.
    heatmaps: the heat-map PNG (None where the cell draws none, or its
        scorer reads no first frames).
    degrade, dynamics_error: exp5's degradation and its measured error.
    """

    cell: str
    label: str
    eval_setup: str
    fold: int
    degrade: Optional[dict] = None
    dynamics_error: Optional[dict] = None
    run: Optional[str] = None
    train_data: Optional[str] = None
    train_seconds: Optional[float] = None
    test: Optional[dict] = None
    resolution: Optional[int] = None
    train_tasks: Optional[int] = None
    eval: Optional[dict] = None
    heatmaps: Optional[str] = None

    def to_json(self) -> dict:
        """The stored row, without the fields that do not apply (None)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_json(cls, row: dict) -> "CellRecord":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(row) - known)
        if unknown or not {"cell", "label", "eval_setup", "fold"} <= set(row):
            raise LfidError(f"A record row has unknown keys {unknown} or lacks cell, label, "
                            f"eval_setup or fold; it was not written by lfid experiment.")
        return cls(**row)


def experiment_folder(home: Path, experiment: Experiment, scale: Scale,
                      holdout: str = "test") -> Path:
    """Where an experiment's record and report live; a tuning run (holdout
    dev) has its own folder beside the real one."""
    suffix = "" if holdout == "test" else f"-{holdout}"
    # A family set that replaces models has its own record: one experiment
    # run with the CNNs and with the transformers keeps both.
    families = f"-{scale.families}" if applies_families(experiment, scale) else ""
    return Path(home) / "experiments" / f"{experiment.name}-{scale.name}{families}{suffix}"


def stored_rows(path: Path) -> dict:
    """(cell, setup, fold) -> CellRecord of the record at ``path`` ({} if none)."""
    stored = read_json(path) or {}
    rows = (CellRecord.from_json(r) for r in stored.get("records", []))
    return {(r.cell, r.eval_setup, r.fold): r for r in rows}


def write_record(path: Path, experiment: Experiment, scale: Scale, rows: dict,
                 holdout: str, log: Callable[[str], None] = print) -> None:
    """Rewrite the experiment's record with ``rows`` merged into what is
    stored, under the record's lock: another driver of the same experiment
    may have written cells since this one read it."""
    with claim(path, f"the record {path.parent.name}", lambda: False, log):
        merged = stored_rows(path)
        merged.update(rows)
        rows.update(merged)
        record = {"experiment": json.loads(json.dumps(asdict(experiment), default=list)),
                  "scale": asdict(scale), "records": [r.to_json() for r in merged.values()],
                  "tested_on": HOLDOUTS[holdout][1], "code_version": code_version()}
        write_json_atomic(path, record, indent=1)
