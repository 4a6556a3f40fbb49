"""Comparisons with intervals: is method A above method B, beyond the noise
of which seeds were trained and which test tasks were drawn?

The public API, for the command line and for notebooks:

- ``Side(label, credits, tasks)``: one method's per-task credits, ``credits``
  mapping a fold key ``(setup, fold, split)`` to a float array (seeds, tasks)
  in percent, its tasks in the order of ``tasks[key]``; ``load_side`` reads
  one from evaluation folders, results.json files or ``RECORD:CELL``.
- ``compare(a, b, pair_seeds=False, clustered=False, borrow=())`` returns a
  ``Comparison`` with ``.difference``, ``.low``, ``.high``,
  ``.distinguishable`` and ``.verdict()``.

The design is crossed: each seed is one trained run scored on every test
task, so a seed's luck is shared by all its tasks, and both sides ran the
same tasks. Within one fold, a side's credits follow the two-way
random-effects model without replication (seeds x tasks),

    C[s, t] = mu + seed[s] + task[t] + residual[s, t],

and the variance of A's mean minus B's is the task term, the variance over
tasks of the per-task difference of seed means divided by the task count
(it carries the residuals of both sides), plus each side's seed term,
``sigma_seed^2 / seeds``. ``sigma_seed^2`` is estimated by the ANOVA method
of moments, ``(MS_seed - MS_residual) / tasks``, truncated at 0 (Searle,
Casella and McCulloch, *Variance Components*, 1992, ch. 4). Folds are
strata with their own tasks and runs: their variances add, divided by the
folds squared. The 95 % interval is ``d +- t * sqrt(V)`` with
Satterthwaite's (1946) degrees of freedom over the task and seed terms, so
three seeds a side (2 degrees of freedom each) widen it as they should.

Why not a bootstrap: resampling tasks, then each side's seeds (the nested
bootstrap lfid used before) counts the residual twice and gives a one-seed
side no seed variance (null experiments: 0.9 % false positives at 3 vs 3,
10.5 % at 1 vs 1); Owen's (2007) two-way "pigeonhole" bootstrap is
conservative in the same way, and with three seeds a resample draws from
three values. The closed form above is exact for the mean, needs no random
draws (its printed ends do not move from one run to the next), and the
calibration tests (tests/test_statistics.py) hold its false-positive rate
within 2-8 % at 3 vs 3 and 5 vs 5 seeds under null simulations fitted to an
archived cell.

A side with one seed has no seed variance to estimate. A scorer without a
seed (PHYRE's RAND and MEM: ``Side.deterministic``) has none; a trained run
either borrows the seed variance pooled from other sides of the same kind
(``borrow``: the record's multi-seed cells of its family), and the verdict
says so, or the comparison covers tasks only: its verdict makes no claim
about seeds and ``distinguishable`` is False.

``pair_seeds``: seed i of A and seed i of B belong together (the same data
order or initial weights, a lever against its baseline): the model is fitted
to the per-seed differences. ``clustered``: templates, not tasks, are the
sampled unit (the interval is then about new templates, not new tasks of
these templates).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.files import stored_path
from lfid.metrics import TaskRecord, task_credit
from lfid.results_file import read_results

LEVEL = 0.95
# The crossing of exp5's ladder (a nonlinear function of the sides) takes
# draws from the same model; this many keep its printed ends stable.
RESAMPLES = 20_000
MIN_RESAMPLES = 1000
# Scorers that have no seed: the same order every time (RAND, MEM, MEM-O).
DETERMINISTIC_SCORERS = ("random", "mem", "mem-o")
TASKS, TEMPLATES = "new tasks of these templates", "new templates"
# A borrowed seed variance from fewer degrees of freedom leaves a one-seed
# comparison above 8 % false positives (1 vs 1, a seed sd of 2.5, 2 df: 9.0 %).
MIN_BORROWED_DF = 4


@dataclass(frozen=True)
class Side:
    """One method's per-task credits: fold key -> float (seeds, tasks) in
    percent, tasks in the order of ``tasks[fold key]``; ``deterministic``:
    its scorer has no seed (a rerun gives the same credits); ``family``: the
    model family it scored with (whose other cells may lend a seed variance)."""

    label: str
    credits: dict
    tasks: dict
    deterministic: bool = False
    family: Optional[str] = None  # the model family its evaluations scored, where one
    evaluations: frozenset = frozenset()  # fingerprints of its evaluations (none shared)

    @property
    def seeds(self) -> int:
        return min(c.shape[0] for c in self.credits.values())

    def on(self, folds: Sequence) -> "Side":
        """The side restricted to ``folds``."""
        return Side(self.label, {k: self.credits[k] for k in folds},
                    {k: self.tasks[k] for k in folds}, self.deterministic, self.family,
                    self.evaluations)

    def auccess(self) -> float:
        """Mean over folds of the seed-mean AUCCESS."""
        return float(np.mean([c.mean() for c in self.credits.values()]))

    def seed_values(self) -> np.ndarray:
        """Per seed, the mean over folds of its AUCCESS (seeds in order)."""
        return np.mean([c[:self.seeds].mean(axis=1) for c in self.credits.values()], axis=0)


def credits_of(results: dict) -> dict:
    """{task: credit in percent} of one results.json."""
    return {t: 100.0 * task_credit(TaskRecord.from_json(r).solved_at)
            for t, r in results["tasks"].items()}


def side_from_results(label: str, results: Sequence[dict],
                      names: Optional[Sequence[str]] = None) -> Side:
    """A side from evaluations (several per fold: seeds); every evaluation
    of a fold must cover the same tasks, and none may be given twice."""
    names = list(names or [f"evaluation {i + 1}" for i in range(len(results))])
    seen, by_fold = {}, {}
    for name, one in zip(names, results):
        fingerprint = json.dumps([one.get("scorer"), one["tasks"], one["eval_setup"],
                                  one["fold"]], sort_keys=True, default=str)
        if fingerprint in seen:
            raise LfidError(f"{label}: {name} is the same evaluation as {seen[fingerprint]}, so "
                            f"it would count as a second seed; give each seed's evaluation "
                            f"once.")
        seen[fingerprint] = name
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
    scorers = [one.get("scorer") or {} for one in results]
    deterministic = all(s.get("name") in DETERMINISTIC_SCORERS for s in scorers)
    families = {(s.get("model") or {}).get("name") if isinstance(s.get("model"), dict) else None
                for s in scorers}
    family = families.pop() if len(families) == 1 else None
    return Side(label, credits, tasks, deterministic, family if isinstance(family, str) else None,
                frozenset(seen))


def lenders(side: Side, others: Sequence[Side]) -> tuple:
    """The sides of ``others`` that may lend ``side`` a seed variance: other
    cells of its model family with 2 or more seeds, pooling at least
    MIN_BORROWED_DF degrees of freedom; () where there are not enough (or
    ``side`` needs none)."""
    if side.deterministic or side.seeds > 1 or side.family is None:
        return ()
    same = tuple(o for o in others if o is not side and o.family == side.family and o.seeds > 1)
    pooled = pooled_seed_variance(same)
    return same if pooled is not None and pooled[1] >= MIN_BORROWED_DF else ()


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


def _record_without_cell(path: Path) -> None:
    """Refuse a record given without ``:CELL``, naming its cells."""
    from lfid.experiment.records import RECORD, read_record

    record = path / RECORD if path.is_dir() else path
    if record.name != RECORD or not record.is_file():
        return
    cells = [c["id"] for c in read_record(record)["experiment"]["cells"]
             if (c.get("group") or c["id"]) == c["id"]]
    raise LfidError(f"{record} is an experiment record; name one of its cells as "
                    f"{record}:CELL, one of: {', '.join(cells)}.")


def load_side(label: str, paths: Sequence, eval_setup: Optional[str] = None,
              fold: Optional[int] = None) -> Side:
    """A side from evaluation folders, results.json files, or ``RECORD:CELL``
    (every seed of an experiment record's cell); with ``eval_setup`` (a
    phyre setup name) or ``fold``, only its evaluations of that setup or fold."""
    files = []
    for path in paths:
        from_record = _record_cell(path)
        if from_record is not None:
            files += from_record
            continue
        path = Path(path)
        _record_without_cell(path)
        files.append(path / "results.json" if path.is_dir() else path)
    if len({str(Path(f).resolve()) for f in files}) < len(files):
        raise LfidError(f"{label}: an evaluation is given twice; give each seed's evaluation "
                        f"once.")
    results = [read_results(file) for file in files]
    for key, wanted in (("eval_setup", eval_setup), ("fold", fold)):
        if wanted is None:
            continue
        kept = [(r, f) for r, f in zip(results, files) if r[key] == wanted]
        if not kept:
            found = ", ".join(sorted({str(r[key]) for r in results}))
            raise LfidError(f"{label}: none of its evaluations is of {key.replace('_', ' ')} "
                            f"{wanted} (they are of {found}).")
        results, files = [r for r, _ in kept], [f for _, f in kept]
    return side_from_results(label, results, [str(f) for f in files])


@dataclass(frozen=True)
class Comparison:
    """A's AUCCESS minus B's, with its interval at ``level``.

    covers: "seeds and tasks", or "tasks only" where a side of one seed has
        no seed variance (then ``distinguishable`` is False: no claim about
        seeds); borrowed: where a one-seed side's seed variance came from.
    population: what the interval generalises to (new tasks of these
        templates, or new templates when clustered).
    dropped: folds that only one side ran, left out.
    """

    a: str
    b: str
    difference: float
    low: float
    high: float
    level: float
    folds: int
    tasks: int
    seeds: tuple
    covers: str = "seeds and tasks"
    population: str = TASKS
    borrowed: Optional[str] = None
    paired: bool = False
    dropped: tuple = ()
    df: float = float("inf")

    @property
    def seeds_covered(self) -> bool:
        return self.covers == "seeds and tasks"

    @property
    def distinguishable(self) -> bool:
        return self.seeds_covered and (self.low > 0 or self.high < 0)

    def verdict(self) -> str:
        span = f"[{self.low:.2f}, {self.high:.2f}]"
        paired = ", paired" if self.paired else ""
        size = (f"{self.tasks} tasks, {self.folds} fold{'s' if self.folds != 1 else ''}, "
                f"{self.seeds[0]} vs {self.seeds[1]} seeds{paired}")
        about = f"{int(self.level * 100)} % over new seeds and {self.population}"
        if self.borrowed:
            about += f"; seed variance borrowed from {self.borrowed}"
        if not self.seeds_covered:
            return (f"{self.a} minus {self.b} is {self.difference:.2f} {span} on these seeds "
                    f"({size}; 1 seed: the interval covers tasks only, so no claim about seeds)")
        if self.low > 0:
            return f"{self.a} above {self.b} by {self.difference:.2f} {span} ({size}; {about})"
        if self.high < 0:
            return f"{self.a} below {self.b} by {-self.difference:.2f} {span} ({size}; {about})"
        return (f"{self.a} and {self.b} are not distinguishable at this size: difference "
                f"{self.difference:.2f} {span} ({size}; {about})")


def shared_folds(sides: Sequence[Side]) -> list:
    """The fold keys every side ran, checked to hold the same tasks."""
    folds = sorted(set.intersection(*(set(side.credits) for side in sides)))
    if not folds:
        held = "; ".join(f"{side.label} ran {_fold_names(side.credits)}" for side in sides)
        raise LfidError(f"The sides share no evaluated fold ({held}); compare evaluations of the "
                        f"same setup, fold and split.")
    for key in folds:
        for side in sides[1:]:
            if side.tasks[key] != sides[0].tasks[key]:
                raise LfidError(f"{sides[0].label} and {side.label} evaluated different tasks "
                                f"of {key[0]} fold {key[1]}; compare evaluations of the same "
                                f"tasks.")
    return folds


def _fold_names(keys) -> str:
    return ", ".join(f"{k[0]} fold {k[1]} ({k[2]})" for k in sorted(keys))


# -- the model, on arrays with any leading axes (the calibration tests pass many trials) ----

def seed_variance(credits: np.ndarray) -> np.ndarray:
    """The ANOVA estimate of the seed effect's variance, truncated at 0:
    float (...,) from credits (..., seeds, tasks), seeds >= 2."""
    seeds, tasks = credits.shape[-2:]
    by_seed = credits.mean(axis=-1)
    by_task = credits.mean(axis=-2)
    grand = by_seed.mean(axis=-1)
    ms_seed = tasks * by_seed.var(axis=-1, ddof=1)
    residual = credits - by_seed[..., :, None] - by_task[..., None, :] + grand[..., None, None]
    ms_residual = (residual ** 2).sum(axis=(-2, -1)) / ((seeds - 1) * (tasks - 1))
    return np.maximum(0.0, (ms_seed - ms_residual) / tasks)


def _unit_means(values: np.ndarray, units: Optional[np.ndarray]) -> np.ndarray:
    """(..., T) values averaged within each unit (template) -> (..., K); as is without units."""
    if units is None:
        return values
    labels = np.unique(units)
    return np.stack([values[..., units == u].mean(axis=-1) for u in labels], axis=-1)


def fold_terms(a: np.ndarray, b: np.ndarray, pair_seeds: bool = False,
               units: Optional[np.ndarray] = None, a_seed: Optional[tuple] = None,
               b_seed: Optional[tuple] = None) -> tuple:
    """One fold's (difference, [(variance, df), ...]) of A's mean minus B's.

    a, b: (..., seeds, tasks). units: a template label per task (clustered).
    a_seed / b_seed: (sigma_seed^2, df) to use for a side of one seed (0 and
    inf for a seedless scorer, a borrowed estimate otherwise); None there
    leaves its seed term out (the interval then covers tasks only).
    """
    difference = a.mean(axis=(-2, -1)) - b.mean(axis=(-2, -1))
    if pair_seeds:
        per_seed = a - b
        per_task = _unit_means(per_seed.mean(axis=-2), units)
        n = per_task.shape[-1]
        terms = [(per_task.var(axis=-1, ddof=1) / n, n - 1)]
        seeds = per_seed.shape[-2]
        if seeds > 1:
            terms.append((seed_variance(per_seed) / seeds, seeds - 1))
        return difference, terms
    per_task = _unit_means(a.mean(axis=-2) - b.mean(axis=-2), units)
    n = per_task.shape[-1]
    terms = [(per_task.var(axis=-1, ddof=1) / n, n - 1)]
    for side, given in ((a, a_seed), (b, b_seed)):
        seeds = side.shape[-2]
        if seeds > 1:
            terms.append((seed_variance(side) / seeds, seeds - 1))
        elif given is not None:
            terms.append((np.broadcast_to(np.asarray(given[0], float), difference.shape),
                          given[1]))
    return difference, terms


def t_interval(difference, terms: list, level: float = LEVEL) -> tuple:
    """(low, high, df): ``difference +- t * sqrt(sum of variances)`` with
    Satterthwaite's degrees of freedom; arrays broadcast."""
    from scipy.stats import t as student

    variance = sum(v for v, _ in terms)
    denominator = sum(np.asarray(v, float) ** 2 / d for v, d in terms if np.isfinite(d))
    with np.errstate(divide="ignore", invalid="ignore"):
        df = np.where(denominator > 0, variance ** 2 / np.where(denominator > 0, denominator, 1),
                      np.inf)
    half = student.ppf(0.5 + level / 2.0, df) * np.sqrt(variance)
    return difference - half, difference + half, df


def combine_folds(per_fold: list) -> tuple:
    """(difference, terms) of the mean over folds of per-fold (difference, terms)."""
    count = len(per_fold)
    difference = sum(d for d, _ in per_fold) / count
    terms = [(v / count ** 2, df) for _, fold in per_fold for v, df in fold]
    return difference, terms


def pooled_seed_variance(sides: Sequence[Side]) -> Optional[tuple]:
    """(sigma_seed^2, df) pooled over the multi-seed folds of ``sides``
    (weighted by their degrees of freedom), None where none has 2 seeds."""
    estimates = [(float(seed_variance(c)), c.shape[0] - 1) for side in sides
                 for c in side.credits.values() if c.shape[0] >= 2]
    if not estimates:
        return None
    df = sum(d for _, d in estimates)
    return sum(v * d for v, d in estimates) / df, df


def compare(a: Side, b: Side, level: float = LEVEL, pair_seeds: bool = False,
            clustered: bool = False, borrow: Sequence[Side] = ()) -> Comparison:
    """A - B on the folds both ran, with the crossed design's t interval.

    pair_seeds: seed i of A and of B belong together (equal seed counts).
    clustered: templates are the sampled unit. borrow: sides whose pooled
    seed variance stands in for a one-seed trained side's."""
    folds = shared_folds([a, b])
    if a.evaluations & b.evaluations and not pair_seeds:
        # Unpaired, a run on both sides would count its luck as noise of neither.
        raise LfidError(f"{a.label} and {b.label} share an evaluation (the same run scored on the "
                        f"same tasks, e.g. a cell reused by two records); compare other runs, or "
                        f"pass --pair-seeds where seed i of both sides belong together.")
    dropped = tuple(sorted(set(a.credits) ^ set(b.credits)))
    counts = (min(a.credits[k].shape[0] for k in folds), min(b.credits[k].shape[0] for k in folds))
    if pair_seeds and counts[0] != counts[1]:
        raise LfidError(f"Paired seeds need the same number of seeds on both sides; {a.label} "
                        f"has {counts[0]}, {b.label} {counts[1]}.")
    pooled = pooled_seed_variance(borrow) if borrow else None
    if borrow and (pooled is None or pooled[1] < MIN_BORROWED_DF):
        raise LfidError(f"The sides to borrow a seed variance from give "
                        f"{0 if pooled is None else pooled[1]} degrees of freedom; borrow from "
                        f"at least {MIN_BORROWED_DF} (two 3-seed cells, or one of 5 seeds).")

    def one_seed(side: Side) -> Optional[tuple]:
        return (0.0, np.inf) if side.deterministic else pooled

    covered = pair_seeds or all(n > 1 or one_seed(s) is not None
                                for n, s in zip(counts, (a, b)))
    per_fold = []
    for key in folds:
        units = np.array([t.split(":")[0] for t in a.tasks[key]]) if clustered else None
        per_fold.append(fold_terms(a.credits[key][:counts[0]], b.credits[key][:counts[1]],
                                   pair_seeds, units, one_seed(a), one_seed(b)))
    difference, terms = combine_folds(per_fold)
    low, high, df = t_interval(difference, terms, level)
    borrowed = None
    if pooled is not None and any(n == 1 and not s.deterministic for n, s in zip(counts, (a, b))):
        borrowed = f"{' + '.join(s.label for s in borrow)} ({pooled[1]:.0f} df)"
    return Comparison(a.label, b.label, float(difference), float(low), float(high), level,
                      len(folds), sum(len(a.tasks[k]) for k in folds), counts,
                      covers="seeds and tasks" if covered else "tasks only",
                      population=TEMPLATES if clustered else TASKS, borrowed=borrowed,
                      paired=pair_seeds, dropped=dropped, df=float(df))


def simulated_means(sides: Sequence[Side], resamples: int = RESAMPLES, seed: int = 0,
                    pair_seeds: bool = False) -> np.ndarray:
    """float (sides, resamples): draws of every side's AUCCESS from the same
    model as ``compare``, for a statistic that is not a mean (exp5's
    crossing): the observed means plus a task part (the covariance of the
    per-task seed means, shared by all sides, over the tasks) and a seed part
    (the seed effects' covariance over the seeds, shared across sides where
    ``pair_seeds``), each a multivariate t with its own degrees of freedom."""
    if resamples < MIN_RESAMPLES:
        raise LfidError(f"Take at least {MIN_RESAMPLES} resamples, got {resamples}.")
    folds = shared_folds(sides)
    k = len(sides)
    parts = {"tasks": [np.zeros((k, k)), []], "seeds": [np.zeros((k, k)), []]}
    for key in folds:
        stacked = [side.credits[key] for side in sides]
        seeds = min(c.shape[0] for c in stacked)
        by_task = np.stack([c[:seeds].mean(axis=0) for c in stacked])  # (k, T)
        tasks = by_task.shape[1]
        parts["tasks"][0] += np.atleast_2d(np.cov(by_task)) / tasks
        parts["tasks"][1].append(tasks - 1)
        if seeds > 1:
            seed_cov = _seed_covariance([c[:seeds] for c in stacked])
            parts["seeds"][0] += (seed_cov if pair_seeds else np.diag(np.diag(seed_cov))) / seeds
            parts["seeds"][1].append(seeds - 1)
    rng = np.random.default_rng(seed)
    means = np.array([side.on(folds).auccess() for side in sides])
    draws = np.repeat(means[None, :], resamples, axis=0)
    for covariance, dfs in parts.values():
        if not dfs:
            continue
        normal = rng.multivariate_normal(np.zeros(k), covariance / len(folds) ** 2,
                                         size=resamples, method="eigh")
        df = sum(dfs)  # the folds' degrees of freedom add, as in a pooled variance
        draws += normal * np.sqrt(df / rng.chisquare(df, size=resamples))[:, None]
    return draws.T


def _seed_covariance(stacked: list) -> np.ndarray:
    """The seed effects' covariance matrix between sides whose seed i belong
    together (the cross-product form of ``seed_variance``), made positive
    semi-definite."""
    seeds, tasks = stacked[0].shape
    residuals, by_seed = [], []
    for c in stacked:
        rows, cols = c.mean(axis=1), c.mean(axis=0)
        residuals.append(c - rows[:, None] - cols[None, :] + c.mean())
        by_seed.append(rows)
    by_seed = np.stack(by_seed)
    k = len(stacked)
    matrix = np.cov(by_seed) if k > 1 else np.array([[by_seed.var(ddof=1)]])
    cross = np.array([[(residuals[i] * residuals[j]).sum() / ((seeds - 1) * (tasks - 1))
                       for j in range(k)] for i in range(k)])
    values, vectors = np.linalg.eigh(np.atleast_2d(matrix) - cross / tasks)
    return (vectors * np.maximum(values, 0.0)) @ vectors.T


def interval(draws: np.ndarray, level: float = LEVEL) -> tuple:
    """The central ``level`` interval of draws (percentile method)."""
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(draws, [alpha, 1.0 - alpha])
    return float(low), float(high)


def mean_std_text(values: Sequence[float]) -> str:
    """'m ± s (n seeds)' with the sample std; 'm (1 seed)' for one value."""
    values = list(values)
    if len(values) == 1:
        return f"{values[0]:.2f} (1 seed)"
    return f"{np.mean(values):.2f} ± {np.std(values, ddof=1):.2f} ({len(values)} seeds)"


def summary_lines(sides: Sequence[Side], comparison: Optional[Comparison] = None) -> list:
    """Each side's AUCCESS (on the folds the comparison shares), then the verdict."""
    if comparison is not None:
        sides = [side.on(shared_folds(sides)) for side in sides]
    lines = [f"{side.label}: AUCCESS {mean_std_text(side.seed_values())}" for side in sides]
    if comparison is not None:
        if comparison.dropped:
            lines.append(f"(left out, run by one side only: {_fold_names(comparison.dropped)})")
        lines.append(comparison.verdict())
    return lines
