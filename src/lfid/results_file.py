"""Reading an evaluation's ``results.json`` that may come from anywhere (a
colleague's archive, an exported folder, a hand-edited file): its shape is
checked before any figure is computed from it, and a file that is not an
evaluation is refused in one sentence naming it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

from lfid.errors import LfidError
from lfid.metrics import MAX_ATTEMPTS

RESULTS_NAME = "results.json"
# The keys of an evaluation with their types: what a comparison reads
# (COMPARED), and what an export and its model card read besides (EXPORTED).
TYPES = {"eval_setup": str, "fold": int, "split": str, "tasks": dict, "candidates": int,
         "scorer": dict, "auccess": (int, float), "num_tasks": int}
COMPARED = ("eval_setup", "fold", "tasks")
EXPORTED = ("eval_setup", "fold", "split", "tasks", "candidates", "scorer", "auccess", "num_tasks")


def check_results(data, where: str, required=COMPARED) -> dict:
    """``data`` (a results.json's content) if it is an evaluation: the
    ``required`` keys present, every key of TYPES of its type, a known
    setup, a named scorer, and one well-formed record per task (attempts
    0-100, solved true or false, a solved task attempted); refused in one
    sentence naming ``where`` otherwise."""
    from lfid.tasks import EVAL_SETUPS

    fix = "pass a results.json written by `lfid evaluate` or `lfid experiment`"
    if not isinstance(data, Mapping):
        raise LfidError(f"{where} is not an evaluation (it holds no JSON object); {fix}.")
    for key, kind in TYPES.items():
        value = data.get(key)
        if (key in required and value is None) or (value is not None and (
                isinstance(value, bool) or not isinstance(value, kind))):
            raise LfidError(f"{where} is not an evaluation: its {key!r} is missing or of the "
                            f"wrong type; {fix}.")
    if data["eval_setup"] not in EVAL_SETUPS:
        raise LfidError(f"{where}: eval_setup {data['eval_setup']!r:.60} is none of PHYRE's "
                        f"({', '.join(EVAL_SETUPS)}); {fix}.")
    if "scorer" in data and not isinstance(data["scorer"].get("name"), str):
        raise LfidError(f"{where}: its scorer has no name; {fix}.")
    if not data["tasks"]:
        raise LfidError(f"{where} evaluated no task, so it has no AUCCESS to compare; "
                        f"evaluate at least one task.")
    for task, record in data["tasks"].items():
        attempts = record.get("attempts") if isinstance(record, Mapping) else None
        solved = record.get("solved") if isinstance(record, Mapping) else None
        if (isinstance(attempts, bool) or not isinstance(attempts, int)
                or not 0 <= attempts <= MAX_ATTEMPTS or not isinstance(solved, bool)
                or (solved and attempts < 1)):
            raise LfidError(f"{where}: task {task!r:.40} has no valid record (attempts 0-"
                            f"{MAX_ATTEMPTS}, solved true or false); {fix}.")
    return dict(data)


def read_results(path, required=COMPARED) -> dict:
    """The checked evaluation in ``path`` (a results.json, or a folder holding one)."""
    path = Path(path)
    file = path / RESULTS_NAME if path.is_dir() else path
    if not file.is_file():
        raise LfidError(f"{file} does not exist; pass an evaluation folder or its results.json.")
    try:
        data = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise LfidError(f"{file} is not readable JSON ({type(error).__name__}); pass a "
                        f"results.json written by `lfid evaluate` or `lfid experiment`.") from None
    return check_results(data, str(file), required)


def summary_table(results: dict) -> str:
    """A short text summary: overall AUCCESS and per template."""
    lines = [f"{results['scorer']['name']} on {results['eval_setup']} fold {results['fold']} "
             f"({results['split']}, {results['num_tasks']} tasks, {results['candidates']} "
             f"candidates): AUCCESS {results['auccess']:.2f}",
             f"solved {results['solved']}/{results['num_tasks']}, "
             f"{results['simulations_per_task']:.1f} attempts simulated per task"
             + (f" (+{results['scoring_inputs_per_task']} {results['scorer_needs']} for scoring)"
                if results["scoring_inputs_per_task"] else "")
             + f", {results['seconds']:.0f} s",
             f"{'template':>8} {'AUCCESS':>8}"]
    if results["scorer"].get("name") == "mem":
        lines.insert(1, f"mem ranks the first {results['scorer']['actions']} standard actions of "
                        f"its status cache (PHYRE's MemoizeAgent ranks all 100,000), learned from "
                        f"{results['scorer'].get('learned_from', 'the training tasks')}")
    lines += [f"{t:>8} {v:8.2f}" for t, v in results["per_template"].items()]
    return "\n".join(lines)
