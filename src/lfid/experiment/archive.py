"""An experiment's results, kept apart from its store: ``lfid archive RECORD OUT``.

A record (``record.json``) points at evaluation folders and heat maps inside
the store of the home that ran it, so it says little once that home is gone
(a scratch disk wiped, a cluster job's node returned). The archive is the
record with each evaluation's ``results.json`` (its per-task attempts: what
``lfid compare`` and the report's intervals are computed from) and each heat
map copied beside it, and their paths rewritten relative to the record::

    OUT/record.json
    OUT/evaluations/<evaluation folder name>/results.json
    OUT/heatmaps/<run folder name>-heatmaps.png
    OUT/stages.jsonl  (each stage's wall time, where the experiment kept them)

A few KiB per evaluation, no weights (``lfid export`` shares a run's), so it
can be committed or attached to a paper. ``lfid report OUT/record.json`` and
``lfid compare OUT/record.json:CELL --against OUT/record.json:OTHER`` read it
as they read a live record: a stored path is taken relative to the record's
folder (``stored_path``), and an absolute one, as a live record holds, stays
as it is.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from lfid.errors import LfidError
from lfid.evaluate import RESULTS_NAME
from lfid.experiment.records import RECORD, STAGE_TIMES, record_file
from lfid.files import read_json, stored_path, write_json_atomic

EVALUATIONS = "evaluations"
HEATMAPS = "heatmaps"


def archive_record(record_path: Path, out: Path) -> Path:
    """Copy the record at ``record_path`` with every evaluation's results and
    heat map into ``out`` (created; an existing archive there is replaced);
    returns the archived record's path."""
    record_path = record_file(record_path)
    record = read_json(record_path)
    if record is None or "records" not in record:
        raise LfidError(f"{record_path} is not an experiment record; pass the record.json that "
                        f"`lfid experiment` wrote (under $LFID_HOME/experiments/).")
    out = Path(out)
    if out.resolve() == record_path.parent.resolve():
        raise LfidError(f"{out} holds the record itself; archive it to another folder.")
    for sub in (EVALUATIONS, HEATMAPS):  # replace, so no stale file survives a rerun
        shutil.rmtree(out / sub, ignore_errors=True)
    for row in record["records"]:
        evaluation = row.get("eval")
        if evaluation and evaluation.get("folder"):
            source = stored_path(record_path, evaluation["folder"]) / RESULTS_NAME
            if not source.is_file():
                raise LfidError(f"{source} is missing, so cell {row['cell']!r} cannot be "
                                f"archived; run the experiment again to remake it.")
            target = Path(EVALUATIONS) / source.parent.name
            (out / target).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, out / target / RESULTS_NAME)
            evaluation["folder"] = target.as_posix()
        if row.get("heatmaps"):
            source = stored_path(record_path, row["heatmaps"])
            if source.is_file():
                # Every run's map is <run>/heatmaps.png: the run's name keeps them apart.
                target = Path(HEATMAPS) / f"{source.parent.name}-{source.name}"
                (out / HEATMAPS).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, out / target)
                row["heatmaps"] = target.as_posix()
            else:  # the report draws what exists; a lost map is dropped, not dangling
                del row["heatmaps"]
    times = record_path.parent / STAGE_TIMES
    if times.is_file():
        shutil.copyfile(times, out / STAGE_TIMES)
    write_json_atomic(out / RECORD, record, indent=1)
    return out / RECORD
