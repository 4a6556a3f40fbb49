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
# Each stage run for the experiment: {"kind", "name", "seconds"} a line, appended.
STAGE_TIMES = "stages.jsonl"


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


NUMBER = (int, float)
# What a row's evaluation and test losses hold, by type (a key may be absent).
_EVAL_FIELDS = {"folder": str, "auccess": NUMBER, "num_tasks": int, "solved": int,
                "candidates": int, "simulations_per_task": NUMBER, "seconds": NUMBER,
                "per_template": dict}
_EVAL_REQUIRED = ("auccess", "num_tasks", "candidates", "seconds", "per_template")  # the report reads them
_TEST_FIELDS = {"loss": NUMBER, "bce": NUMBER, "dynamics": NUMBER, "decoupling": NUMBER,
                "accuracy": NUMBER, "samples": int}


def _typed(mapping: dict, table: dict, required=()) -> bool:
    """Every key of ``table`` present in ``mapping`` is of its type, and the required ones are there."""
    return all(k in mapping for k in required) and all(
        mapping[k] is None if k == "folder" and mapping.get(k) is None else
        (isinstance(mapping[k], kind) and not isinstance(mapping[k], bool))
        for k, kind in table.items() if k in mapping)


def read_record(path: Path) -> dict:
    """The record at ``path`` (a record.json, or a folder holding one) as
    stored, after checking it holds what ``lfid report`` and ``lfid compare``
    read: the experiment and its cells, the scale and every row, each of its
    fields' types (``lfid.validate``); refused in one sentence otherwise."""
    from lfid.experiment.spec import Cell
    from lfid.validate import dataclass_from_json

    path = record_file(path)
    fix = "pass a record.json written by `lfid experiment` or `lfid archive`"
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        raise LfidError(f"{path} is not a readable experiment record; {fix}.") from None
    if not isinstance(data, dict) or not isinstance(data.get("records"), list) \
            or not isinstance(data.get("experiment"), dict):
        raise LfidError(f"{path} is not an experiment record; {fix}.")
    experiment = dict(data["experiment"])
    cells = experiment.get("cells")
    if not isinstance(cells, list):
        raise LfidError(f"{path}: the experiment lists no cells; {fix}.")
    experiment["cells"] = [dataclass_from_json(Cell, c, f"{path} (a cell)") for c in cells]
    dataclass_from_json(Experiment, experiment, f"{path} (its experiment)")
    dataclass_from_json(Scale, data.get("scale"), f"{path} (its scale)")
    if data.get("tested_on", "test") not in ("test", "dev"):
        raise LfidError(f"{path}: tested_on must be test or dev; {fix}.")
    for row in data["records"]:
        record = dataclass_from_json(CellRecord, row, f"{path} (a row)")
        evaluation, test = record.eval or {}, record.test or {}
        if not _typed(evaluation, _EVAL_FIELDS, _EVAL_REQUIRED if record.eval else ()) or not all(
                isinstance(v, NUMBER) and not isinstance(v, bool)
                for v in evaluation.get("per_template", {}).values()):
            raise LfidError(f"{path}: the evaluation of cell {record.cell!r:.40} lacks one of its "
                            f"figures ({', '.join(_EVAL_FIELDS)}) or holds one of the wrong type; "
                            f"{fix}.")
        if not _typed(test, _TEST_FIELDS):
            raise LfidError(f"{path}: the test losses of cell {record.cell!r:.40} hold a value "
                            f"of the wrong type; {fix}.")
    return data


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
    may have written cells since this one read it. Rows of cells that the
    experiment no longer has (its file was edited) are dropped, so the record
    never mixes two versions of the file; their outputs stay in the store."""
    with claim(path, f"the record {path.parent.name}", lambda: False, log):
        cells = {cell.id for cell in experiment.cells}
        every = {**stored_rows(path), **rows}
        dropped = sorted({key[0] for key in every} - cells)
        if dropped:
            log(f"  the record drops the rows of cells the experiment file no longer has: "
                f"{', '.join(dropped)}")
        merged = {key: row for key, row in every.items() if key[0] in cells}
        rows.clear()  # the caller's view is the record's
        rows.update(merged)
        record = {"experiment": json.loads(json.dumps(asdict(experiment), default=list)),
                  "scale": asdict(scale), "records": [r.to_json() for r in merged.values()],
                  "tested_on": HOLDOUTS[holdout][1], "code_version": code_version()}
        write_json_atomic(path, record, indent=1)
