"""exp5's report part: AUCCESS against dynamics error, and where GD falls to LfI.

A curve is one (kind, regime, seed): the undegraded GD cell at error 0, then
each rung's (pixel MSE, AUCCESS), by level. Its crossing is the error at
which the curve, linearly interpolated between rungs, first falls below the
LfI cell's AUCCESS (same seed). Uncertainty: the spread over seeds where the
ladder has several, and in every case a bootstrap over test tasks (the same
resampled tasks for the curve and its LfI line, from each evaluation's
per-task results in the store).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from lfid.files import read_json
from lfid.metrics import task_credit
from lfid.report.figures import save_figure

BOOTSTRAP = 1000
KIND_COLOURS = {"perturb": "#1f77b4", "blur": "#ff7f0e", "displace": "#2ca02c"}
REGIME_STYLES = {"test": "--", "train": "-"}


def _task_credits(row) -> Optional[dict]:
    """{task: credit in percent} of a CellRecord's evaluation, from its results.json."""
    results = read_json(Path(row.eval["folder"]) / "results.json") if row.eval else None
    if results is None:
        return None
    return {t: 100.0 * task_credit(r["attempts"] if r["solved"] else None)
            for t, r in results["tasks"].items()}


def crossing(errors, values, line: float) -> float:
    """The error where the curve (errors ascending with the level) first
    falls below ``line``: 0.0 if it starts below, inf if it never does."""
    if values[0] < line:
        return 0.0
    for i in range(1, len(values)):
        if values[i] < line:
            x0, x1, y0, y1 = errors[i - 1], errors[i], values[i - 1], values[i]
            return float(x0 + (y0 - line) * (x1 - x0) / (y0 - y1))
    return float("inf")


class Ladder:
    """The curves of one setup of an exp5 record (fold means)."""

    def __init__(self, record, setup: str):
        self.record, self.setup = record, setup
        self.spec = record.experiment["ladder"]
        cells = {c["id"]: c for c in record.cells}
        base = cells[self.spec["of"]]
        self.curves = {}  # (kind, regime, seed) -> [(level, cell id)], level 0 = base
        self.lfi = {}  # seed -> LfI cell id
        self.base = {}  # seed -> GD cell id
        for cell in record.cells:
            degrade = cell.get("degrade")
            if degrade is None:
                continue
            seed = degrade.get("seed", 0)
            suffix = "" if seed == base["seed"] else f"-s{seed}"
            self.base[seed] = self.spec["of"] + suffix
            self.lfi[seed] = self.spec["lfi"] + suffix
            self.curves.setdefault((degrade["kind"], degrade["regime"], seed), []).append(
                (degrade["level"], cell["id"]))

    def _rows(self, cell_id: str) -> list:
        return [r for r in self.record.rows(cell_id, self.setup) if r.eval is not None]

    def value(self, cell_id: str) -> Optional[float]:
        values = [r.eval["auccess"] for r in self._rows(cell_id)]
        return float(np.mean(values)) if values else None

    def error(self, cell_id: str, key: str = "pixel_mse") -> Optional[float]:
        if cell_id in self.base.values():
            return 0.0
        values = [r.dynamics_error[key] for r in self.record.rows(cell_id, self.setup)
                  if r.dynamics_error]
        return float(np.mean(values)) if values else None

    def points(self, key: tuple) -> list:
        """[(level, error, AUCCESS, cell id)] of a curve's finished rungs, from 0."""
        kind, regime, seed = key
        rungs = [(0.0, self.base[seed])] + sorted(self.curves[key])
        out = [(level, self.error(c), self.value(c), c) for level, c in rungs]
        return [p for p in out if p[1] is not None and p[2] is not None]

    def crossing(self, key: tuple) -> Optional[float]:
        line = self.value(self.lfi[key[2]])
        points = self.points(key)
        if line is None or len(points) < 2:
            return None
        return crossing([p[1] for p in points], [p[2] for p in points], line)

    def bootstrap(self, key: tuple, seed: int = 0) -> Optional[tuple]:
        """(16th, 84th percentile) of the crossing over test-task resamples
        (one fold: the first with every evaluation stored)."""
        points = self.points(key)
        ids = [p[3] for p in points] + [self.lfi[key[2]]]
        for fold in sorted({r.fold for r in self._rows(ids[0])}):
            credits = []
            for cell_id in ids:
                row = next((r for r in self._rows(cell_id) if r.fold == fold), None)
                credits.append(_task_credits(row) if row else None)
            if any(c is None for c in credits) or len(points) < 2:
                continue
            tasks = sorted(credits[0])
            if any(sorted(c) != tasks for c in credits):
                continue
            table = np.array([[c[t] for t in tasks] for c in credits])  # (cells + 1, tasks)
            rng = np.random.default_rng(seed)
            picks = rng.integers(0, len(tasks), (BOOTSTRAP, len(tasks)))
            means = table[:, picks].mean(axis=-1)  # (cells + 1, BOOTSTRAP)
            errors = [p[1] for p in points]
            found = np.array([crossing(errors, means[:-1, b], means[-1, b])
                              for b in range(BOOTSTRAP)])
            # 'nearest': a resample whose curve never falls below LfI gives inf.
            return tuple(float(v) for v in np.quantile(found, [0.16, 0.84], method="nearest"))
        return None


def _text(value: Optional[float]) -> str:
    if value is None:
        return "–"
    if value == float("inf"):
        return "never"
    return f"{value:.4f}"


def ladder_section(record, out_dir: Path) -> list:
    """The exp5 lines of the report: the figure, the crossings, the rungs."""
    if not record.experiment.get("ladder"):
        return []
    lines = []
    for setup in record.setups:
        ladder = Ladder(record, setup)
        if not ladder.curves:
            continue
        name = {"ball_within_template": "within", "ball_cross_template": "cross"}[setup]
        path = _figure(ladder, record, out_dir / f"{record.name}-{name}-ladder.png")
        lines += ["", f"![AUCCESS against dynamics error, {name}]({path.name})", "",
                  f"Where GD 4-frame falls to LfI ({name}; pixel MSE of frames 1-3 against the "
                  f"true rollout, as exp3's dynamics loss; 'never' = still above LfI at the "
                  f"largest error; interval = 16th-84th percentile of 1,000 bootstrap resamples "
                  f"of the test tasks):", "",
                  "| kind | regime | seed | crossing (pixel MSE) | bootstrap interval |",
                  "|---|---|---|---|---|"]
        by_kind: dict = {}
        for key in sorted(ladder.curves):
            kind, regime, seed = key
            value = ladder.crossing(key)
            interval = ladder.bootstrap(key)
            by_kind.setdefault((kind, regime), []).append(value)
            lines.append(f"| {kind} | {regime} | {seed} | {_text(value)} | "
                         + (f"{_text(interval[0])} - {_text(interval[1])}" if interval else "–")
                         + " |")
        if any(len(v) > 1 for v in by_kind.values()):
            lines += ["", "Across seeds (mean ± std of the crossings):", ""]
            for (kind, regime), values in sorted(by_kind.items()):
                finite = [v for v in values if v is not None and np.isfinite(v)]
                if len(finite) > 1:
                    lines.append(f"- {kind}, {regime}: {np.mean(finite):.4f} ± "
                                 f"{np.std(finite, ddof=1):.4f} ({len(finite)} seeds)")
        lines += ["", f"The rungs ({name}, fold means; position error = mean centroid distance "
                  f"of the moving bodies, fraction of the image side):", "",
                  "| kind | level | regime | seed | pixel MSE | position error | AUCCESS |",
                  "|---|---|---|---|---|---|---|"]
        for key in sorted(ladder.curves):
            for level, error, value, cell_id in ladder.points(key)[1:]:
                position = ladder.error(cell_id, "position_error")
                lines.append(f"| {key[0]} | {level:g} | {key[1]} | {key[2]} | {error:.4f} | "
                             f"{position:.4f} | {value:.2f} |")
    return lines


def _figure(ladder: Ladder, record, out_png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.2, 3.4))
    seeds = sorted({key[2] for key in ladder.curves})
    for kind in KIND_COLOURS:
        for regime, style in REGIME_STYLES.items():
            keys = [(kind, regime, s) for s in seeds if (kind, regime, s) in ladder.curves]
            curves = [ladder.points(k) for k in keys]
            curves = [c for c in curves if len(c) > 1]  # a rung beyond error 0 has finished
            if not curves:
                continue
            length = min(len(c) for c in curves)  # rungs every seed has finished
            errors = np.mean([[p[1] for p in c[:length]] for c in curves], axis=0)
            values = np.array([[p[2] for p in c[:length]] for c in curves])
            axis.errorbar(errors, values.mean(axis=0),
                          yerr=values.std(axis=0) if len(curves) > 1 else None,
                          color=KIND_COLOURS[kind], linestyle=style, marker="o", markersize=3,
                          label=f"{kind}, {'trained on true' if regime == 'test' else 'trained degraded'}")
    lfi = [ladder.value(ladder.lfi[s]) for s in seeds]
    lfi = [v for v in lfi if v is not None]
    if lfi:
        axis.axhline(np.mean(lfi), color="black", linewidth=1, label="LfI (ViT)")
    random = next((c["id"] for c in record.cells if c.get("scorer") == "random"), None)
    if random is not None and ladder.value(random) is not None:
        axis.axhline(ladder.value(random), color="grey", linewidth=1, linestyle=":",
                     label="random")
    placed = [p for p in record.placed if p["eval_setup"] == ladder.setup]
    for marker, cell in zip("^v<>", sorted({p["cell"] for p in placed})):
        rows = [p for p in placed if p["cell"] == cell]
        axis.scatter([np.mean([p["pixel_mse"] for p in rows])],
                     [np.mean([p["auccess"] for p in rows])], marker=marker, color="#d62728",
                     zorder=3, label=f"{rows[0]['label']} ({rows[0]['experiment']})")
    axis.set_xscale("symlog", linthresh=1e-3)
    axis.set_xlim(left=0)
    axis.set_xlabel("dynamics error: pixel MSE of frames 1-3")
    axis.set_ylabel("AUCCESS")
    axis.legend(fontsize=5)
    return save_figure(figure, f"{record.name}: GD 4-frame on degraded dynamics "
                               f"({'within' if 'within' in ladder.setup else 'cross'})", out_png)
