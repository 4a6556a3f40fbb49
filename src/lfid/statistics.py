"""Comparisons with intervals: is method A above method B, beyond the noise
of which seeds were trained and which test tasks were drawn?

A side is one or more evaluations (``results.json``, one per seed and fold)
on the same tasks as the other side's. AUCCESS is a mean of per-task
credits (``lfid.metrics.task_credit``), so a side's AUCCESS on a fold is
the mean over its seeds of the mean over the fold's tasks, and the
difference is averaged over the folds both sides ran.

The 95 % interval comes from a bootstrap that, within each fold (folds are
strata: each keeps its own tasks), resamples the test tasks, paired (the
same draw for both sides, since both ran the same tasks), and the seeds of
each side. scipy's ``bootstrap`` resamples one level of observations and
knows no strata, so it serves the single-fold, single-seed case only; a test
checks that this two-level bootstrap agrees with it there.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.files import read_json, stored_path
from lfid.metrics import TaskRecord, task_credit
from lfid.results_file import read_results

RESAMPLES = 4000
LEVEL = 0.95


@dataclass(frozen=True)
class Side:
    """One method's per-task credits: fold key -> float (seeds, tasks) in
    percent, tasks in the order of ``tasks[fold key]``."""

    label: str
    credits: dict
    tasks: dict

    @property
    def seeds(self) -> int:
        return min(c.shape[0] for c in self.credits.values())

    def auccess(self) -> float:
        """Mean over folds of the seed-mean AUCCESS."""
        return float(np.mean([c.mean() for c in self.credits.values()]))

    def seed_values(self) -> np.ndarray:
        """Per seed, the mean over folds of its AUCCESS (seeds in order)."""
        return np.mean([c.mean(axis=1) for c in self.credits.values()], axis=0)


def credits_of(results: dict) -> dict:
    """{task: credit in percent} of one results.json."""
    return {t: 100.0 * task_credit(TaskRecord.from_json(r).solved_at)
            for t, r in results["tasks"].items()}


def side_from_results(label: str, results: Sequence[dict]) -> Side:
    """A side from evaluations (several per fold: seeds); every evaluation
    of a fold must cover the same tasks."""
    by_fold: dict = {}
    for one in results:
        key = (one["eval_setup"], one["fold"], one.get("split", "test"))
        by_fold.setdefault(key, []).append(credits_of(one))
    credits, tasks = {}, {}
    for key, runs in by_fold.items():
        order = sorted(runs[0])
        if any(sorted(run) != order for run in runs):
            raise LfidError(f"{label}: its evaluations of {key[0]} fold {key[1]} cover different "
                            f"tasks; compare evaluations of the same tasks.")
        credits[key] = np.array([[run[t] for t in order] for run in runs])
        tasks[key] = tuple(order)
    return Side(label, credits, tasks)


def _record_cell(spec: str) -> Optional[list]:
    """The evaluation files of ``RECORD:CELL`` (a record.json of `lfid
    experiment` and a cell id: every seed of its group, every setup and fold
    it ran), or None when ``spec`` is no such pair."""
    from lfid.experiment.records import read_record, record_file  # here: it imports the runner's spec

    path, _, cell = str(spec).rpartition(":")
    if not path or not cell:
        return None
    path = record_file(path)
    if path.suffix != ".json" or not path.is_file():
        return None
    record = read_record(path)
    members = {c["id"] for c in record["experiment"]["cells"] if cell in (c["id"], c.get("group"))}
    rows = [r for r in record["records"] if r["cell"] in members and r.get("eval")
            and isinstance(r["eval"].get("folder"), str)]
    if not rows:
        raise LfidError(f"{path} has no evaluated cell {cell!r}; name a cell id of its "
                        f"experiment file.")
    return [stored_path(path, r["eval"]["folder"]) / "results.json" for r in rows]


def load_side(label: str, paths: Sequence) -> Side:
    """A side from evaluation folders, results.json files, or ``RECORD:CELL``
    (every seed of an experiment record's cell)."""
    files = []
    for path in paths:
        from_record = _record_cell(path)
        if from_record is not None:
            files += from_record
            continue
        path = Path(path)
        files.append(path / "results.json" if path.is_dir() else path)
    return side_from_results(label, [read_results(file) for file in files])


@dataclass(frozen=True)
class Comparison:
    """A's AUCCESS minus B's, with its bootstrap interval at ``level``."""

    a: str
    b: str
    difference: float
    low: float
    high: float
    level: float
    folds: int
    tasks: int
    seeds: tuple

    @property
    def distinguishable(self) -> bool:
        return self.low > 0 or self.high < 0

    def verdict(self) -> str:
        span = f"[{self.low:.2f}, {self.high:.2f}]"
        size = (f"{self.tasks} tasks, {self.folds} fold{'s' if self.folds != 1 else ''}, "
                f"{self.seeds[0]} vs {self.seeds[1]} seeds")
        if self.low > 0:
            return f"{self.a} above {self.b} by {self.difference:.2f} {span} ({size})"
        if self.high < 0:
            return f"{self.a} below {self.b} by {-self.difference:.2f} {span} ({size})"
        return (f"{self.a} and {self.b} are not distinguishable at this size: difference "
                f"{self.difference:.2f} {span} ({size})")


def shared_folds(sides: Sequence[Side]) -> list:
    """The fold keys every side ran, checked to hold the same tasks."""
    folds = sorted(set.intersection(*(set(side.credits) for side in sides)))
    if not folds:
        names = " and ".join(side.label for side in sides)
        raise LfidError(f"{names} share no evaluated fold; compare evaluations of the same "
                        f"setup, fold and split.")
    for key in folds:
        for side in sides[1:]:
            if side.tasks[key] != sides[0].tasks[key]:
                raise LfidError(f"{sides[0].label} and {side.label} evaluated different tasks "
                                f"of {key[0]} fold {key[1]}; compare evaluations of the same "
                                f"tasks.")
    return folds


def bootstrap_means(sides: Sequence[Side], resamples: int = RESAMPLES, seed: int = 0,
                    pair_seeds: bool = False) -> np.ndarray:
    """float (sides, resamples): each side's AUCCESS (mean over the shared
    folds of the seed-mean of the task-mean) under one bootstrap draw.

    Within each fold (a stratum) the test tasks are drawn once for every side
    (paired: all ran the same tasks), and each side's seeds are drawn on
    their own; with ``pair_seeds`` (sides of equal seed count whose seed i
    belong together, as a ladder's rungs scored with base run i) one seed
    draw serves every side.
    """
    folds = shared_folds(sides)
    rng = np.random.default_rng(seed)
    draws = np.zeros((len(sides), resamples))
    for key in folds:
        tasks = sides[0].credits[key].shape[1]
        picks = rng.integers(0, tasks, size=(resamples, tasks))
        counts = {side.credits[key].shape[0] for side in sides}
        if pair_seeds and len(counts) != 1:
            raise LfidError("Paired seeds need the same number of seeds on every side.")
        shared = rng.integers(0, counts.pop(), size=(resamples, sides[0].credits[key].shape[0])) \
            if pair_seeds else None
        for index, side in enumerate(sides):
            credits = side.credits[key]  # (seeds, tasks)
            seeds = shared if pair_seeds else rng.integers(
                0, credits.shape[0], size=(resamples, credits.shape[0]))
            # Mean over the drawn seeds of the mean over the drawn tasks, without
            # building (resamples, seeds, tasks): a task's mean over drawn seeds first.
            per_task = credits[seeds].mean(axis=1)  # (resamples, tasks)
            draws[index] += np.take_along_axis(per_task, picks, axis=1).mean(axis=1)
    return draws / len(folds)


def interval(draws: np.ndarray, level: float = LEVEL) -> tuple:
    """The central ``level`` interval of bootstrap draws (percentile method)."""
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(draws, [alpha, 1.0 - alpha])
    return float(low), float(high)


def compare(a: Side, b: Side, resamples: int = RESAMPLES, level: float = LEVEL,
            seed: int = 0) -> Comparison:
    """A - B on the folds both ran, with a stratified, paired two-level
    bootstrap interval (tasks within each fold, then seeds of each side)."""
    folds = shared_folds([a, b])
    point = float(np.mean([a.credits[k].mean() - b.credits[k].mean() for k in folds]))
    means = bootstrap_means([a, b], resamples, seed)
    low, high = interval(means[0] - means[1], level)
    return Comparison(a.label, b.label, point, low, high, level, len(folds),
                      sum(len(a.tasks[k]) for k in folds), (a.seeds, b.seeds))


def mean_std_text(values: Sequence[float]) -> str:
    """'m ± s (n seeds)' with the sample std; 'm (1 seed)' for one value."""
    values = list(values)
    if len(values) == 1:
        return f"{values[0]:.2f} (1 seed)"
    return f"{np.mean(values):.2f} ± {np.std(values, ddof=1):.2f} ({len(values)} seeds)"


def summary_lines(sides: Sequence[Side], comparison: Optional[Comparison] = None) -> list:
    lines = [f"{side.label}: AUCCESS {mean_std_text(side.seed_values())}" for side in sides]
    if comparison is not None:
        lines.append(comparison.verdict())
    return lines
