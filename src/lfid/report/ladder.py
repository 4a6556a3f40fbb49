"""exp5's report part: AUCCESS against dynamics error, and where GD falls to
the same model without dynamics.

A curve is one (kind, regime): the undegraded GD cell at error 0, then each
rung by level, every point the mean over the ladder's seeds (seed i of a
rung is scored with, or trained like, seed i of the GD cell). Its crossing
is the error at which the seed-mean curve, linearly interpolated between
rungs, first falls below the seed-mean of the ``lfi`` cell: the same
TimeSformer on the first frame alone, trained on the same clips. The
crossing's 95 % interval comes from ``lfid.statistics.simulated_means``:
every point and the line drawn together from the two-way model of seeds and
tasks that ``compare`` uses (the tasks shared by all, the seeds paired
across points), over every fold run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from lfid.report.figures import save_figure
from lfid.statistics import LEVEL, RESAMPLES, Side, compare, mean_std_text, simulated_means

KIND_COLOURS = {"perturb": "#1f77b4", "blur": "#ff7f0e", "displace": "#2ca02c",
                "still": "#9467bd"}
REGIME_STYLES = {"test": "--", "train": "-"}
NOT_PLACED = (
    "exp3's AD models are not placed on this axis. Their predicted frames are continuous RGB, "
    "the rungs' are palette frames: a prediction blurred toward the mean has a pixel MSE no "
    "palette frame with the same bodies can reach, so the two MSEs do not measure the same "
    "thing, and AD's classifier sees the continuous frames. Placing AD needs its frames "
    "quantised to the palette both for the error and for what its classifier sees, which "
    "has not been run.")
PERTURB_NOTE = (
    "`perturb` shows the true future of a neighbouring action (the ball moved by sigma), so "
    "its cost depends on how wide a task's solving regions are as well as on the error: "
    "the neighbour of an action inside a wide region has the same outcome.")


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
    """The curves of one setup of an exp5 record, over its seeds."""

    def __init__(self, record, setup: str):
        self.record, self.setup = record, setup
        self.spec = record.experiment["ladder"]
        self.seeds = len(self.spec.get("seeds", [0]))
        self.curves = {}  # (kind, regime) -> [(level, rung group id)], by level
        for cell in record.cells:
            degrade = cell.get("degrade")
            if degrade is not None:
                self.curves.setdefault((degrade["kind"], degrade["regime"]), []).append(
                    (degrade["level"], cell["id"]))
        for rungs in self.curves.values():
            rungs.sort()
        # Cells finish seed by seed (seed 0's whole ladder first): the curves use
        # the seeds every cell of the ladder has been evaluated with so far.
        groups = [self.spec["of"], self.spec["lfi"]] + [g for rungs in self.curves.values()
                                                        for _, g in rungs]
        self._sides = {}  # group -> Side read from its evaluations (None: not all there)
        self.planned = self.seeds
        self.seeds = min([self.seeds] + [
            len({r.cell for r in record.rows(g, setup) if r.eval is not None}) for g in groups])

    def side(self, group: str) -> Optional[Side]:
        """A cell's first ``self.seeds`` seeds, or None until they are evaluated
        (each cell's results.json files read once per ladder)."""
        if group not in self._sides:
            self._sides[group] = self.record.side(group, self.setup)
        side = self._sides[group]
        if side is None or self.seeds == 0 or side.seeds < self.seeds:
            return None
        return Side(side.label, {k: c[:self.seeds] for k, c in side.credits.items()}, side.tasks)

    def error(self, group: str, key: str = "pixel_mse") -> Optional[float]:
        """Mean over seeds and folds of a rung's measured error."""
        if group == self.spec["of"]:
            return 0.0
        values = [r.dynamics_error[key] for r in self.record.rows(group, self.setup)
                  if r.dynamics_error]
        return float(np.mean(values)) if values else None

    def line(self, key: str = "lfi") -> Optional[Side]:
        return self.side(self.spec[key]) if key in self.spec else None

    def points(self, key: tuple) -> list:
        """[(level, error, Side, group id)] of a curve's points whose every
        seed is evaluated, from the undegraded cell (level 0) on."""
        rungs = [(0.0, self.spec["of"])] + self.curves[key]
        out = [(level, self.error(g), self.side(g), g) for level, g in rungs]
        return [p for p in out if p[1] is not None and p[2] is not None]

    def crossing(self, key: tuple) -> Optional[tuple]:
        """(crossing, low, high): the seed-mean curve's crossing of the line,
        with its bootstrap interval; None until two points and the line exist."""
        line, points = self.line(), self.points(key)
        if key[0] == "still" or line is None or len(points) < 2:
            return None
        errors = [p[1] for p in points]
        value = crossing(errors, [p[2].auccess() for p in points], line.auccess())
        means = simulated_means([p[2] for p in points] + [line], RESAMPLES, pair_seeds=True)
        found = np.array([crossing(errors, means[:-1, b], means[-1, b])
                          for b in range(means.shape[1])])
        alpha = (1.0 - LEVEL) / 2.0
        # 'nearest': a resample whose curve never falls below the line gives inf.
        low, high = np.quantile(found, [alpha, 1.0 - alpha], method="nearest")
        return value, float(low), float(high)

    def not_rising(self) -> list:
        """[(kind, regime, level a, level b, error a, error b)] where a higher
        level measured no larger error."""
        out = []
        for key, rungs in sorted(self.curves.items()):
            errors = [(level, self.error(g)) for level, g in rungs]
            errors = [(level, e) for level, e in errors if e is not None]
            out += [(key[0], key[1], a, b, ea, eb)
                    for (a, ea), (b, eb) in zip(errors, errors[1:]) if eb <= ea]
        return out


def _text(value: Optional[float]) -> str:
    if value is None:
        return "–"
    if value == float("inf"):
        return "never"
    return f"{value:.4f}"


def _short(comparison) -> str:
    words = ("above" if comparison.low > 0 else "below" if comparison.high < 0
             else "not distinguishable")
    return (f"{comparison.difference:+.2f} [{comparison.low:+.2f}, {comparison.high:+.2f}], "
            f"{words}")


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
        lfi_label = next(c["label"] for c in record.cells if c["id"] == ladder.spec["lfi"])
        path = _figure(ladder, record, out_dir / f"{record.name}-{name}-ladder.png")
        lines += ["", f"![AUCCESS against dynamics error, {name}]({path.name})", "",
                  f"Where GD 4-frame falls to {lfi_label} ({name}; error = pixel MSE of frames "
                  f"1-3 against the true rollout, on palette frames; the curve and the line are "
                  f"means over {ladder.seeds} seed{'s' if ladder.seeds != 1 else ''}"
                  + (f" (of the {ladder.planned} planned: the rest have not run yet)"
                     if ladder.seeds < ladder.planned else "") + "; "
                  f"'never' = still above at the largest error; 95 % interval from "
                  f"{RESAMPLES:,} draws of the curve and the line from the two-way model of "
                  f"seeds and tasks, seeds paired across the ladder):", "",
                  "| kind | regime | crossing (pixel MSE) | 95 % interval |", "|---|---|---|---|"]
        for key in sorted(ladder.curves):
            found = ladder.crossing(key)
            if found is not None:
                value = "0 (below from the start)" if found[0] == 0.0 else _text(found[0])
                lines.append(f"| {key[0]} | {key[1]} | {value} | "
                             f"{_text(found[1])} - {_text(found[2])} |")
        line = ladder.line()
        lines += ["", f"The rungs ({name}; AUCCESS mean ± std over seeds; the last column is "
                  f"the rung minus {lfi_label}, 95 % interval; position error = mean centroid "
                  f"distance of the moving colours, fraction of the image side):", "",
                  "| kind | level | regime | pixel MSE | position error | AUCCESS | "
                  f"against {lfi_label} |", "|---|---|---|---|---|---|---|"]
        base = ladder.side(ladder.spec["of"])
        if base is not None:
            against = _short(compare(base, line)) if line is not None else "–"
            lines.append(f"| none | 0 | – | 0 | 0 | {mean_std_text(base.seed_values())} | "
                         f"{against} |")
        for key in sorted(ladder.curves):
            for level, error, side, group in ladder.points(key)[1:]:
                against = _short(compare(side, line)) if line is not None else "–"
                lines.append(f"| {key[0]} | {level:g} | {key[1]} | {error:.4f} | "
                             f"{ladder.error(group, 'position_error'):.4f} | "
                             f"{mean_std_text(side.seed_values())} | {against} |")
        rising = ladder.not_rising()
        checked = [k for k, rungs in ladder.curves.items() if len(rungs) > 1]
        lines.append("")
        if not checked:
            lines.append("- One level per kind: whether the error rises with the level is not "
                         "checked here (the tests check it on real rollouts).")
        else:
            lines += ([f"- The measured error does not rise with the level: {kind} ({regime}) "
                       f"{a:g} -> {b:g} gives {ea:.4f} -> {eb:.4f}." for kind, regime, a, b,
                       ea, eb in rising]
                      or ["- The measured error rises with the level on every kind with more "
                          "than one level."])
        lines += [f"- {PERTURB_NOTE}", f"- {NOT_PLACED}"]
    return lines


def _figure(ladder: Ladder, record, out_png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.2, 3.4))
    for (kind, regime), _ in sorted(ladder.curves.items()):
        points = ladder.points((kind, regime))
        if len(points) < 2:
            continue
        errors = [p[1] for p in points]
        values = np.array([p[2].seed_values() for p in points])  # (points, seeds)
        marker = "*" if kind == "still" else "o"
        axis.errorbar(errors, values.mean(axis=1),
                      yerr=values.std(axis=1, ddof=1) if values.shape[1] > 1 else None,
                      color=KIND_COLOURS.get(kind, "grey"), linestyle=REGIME_STYLES[regime],
                      marker=marker, markersize=6 if kind == "still" else 3,
                      label=f"{kind}, {'trained on true' if regime == 'test' else 'trained degraded'}")
    for key, style, colour in (("lfi", "-", "black"), ("reference", "--", "grey")):
        side = ladder.line(key)
        if side is not None:
            label = next(c["label"] for c in record.cells if c["id"] == ladder.spec[key])
            axis.axhline(side.auccess(), color=colour, linewidth=1, linestyle=style,
                         label=label + ("" if key == "lfi" else " (reference)"))
    random = next((c["id"] for c in record.cells if c.get("scorer") == "random"), None)
    values = record.auccess(random, ladder.setup) if random else []
    if values:
        axis.axhline(np.mean(values), color="grey", linewidth=1, linestyle=":", label="random")
    axis.set_xscale("symlog", linthresh=1e-3)
    axis.set_xlim(left=0)
    axis.set_xlabel("dynamics error: pixel MSE of frames 1-3")
    axis.set_ylabel("AUCCESS (mean over seeds ± std)")
    axis.legend(fontsize=5)
    return save_figure(figure, f"{record.name}: GD 4-frame on degraded dynamics "
                               f"({'within' if 'within' in ladder.setup else 'cross'})", out_png)
