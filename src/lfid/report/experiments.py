"""The experiments report: Markdown and PNG, from stored records alone.

For each experiment record (``record.json``, written by ``lfid experiment``)
it writes the paper's table with our AUCCESS (mean ± std over the folds run)
beside the published values and the scale each ran at; for exp2 the
frames-vs-AUCCESS curve; for exp3 the test losses of paper Table 3; heat
maps where a cell drew them; and per-template AUCCESS. Nothing is simulated
or trained here.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.experiment.records import CellRecord, read_record, record_file
from lfid.files import read_json, stored_path
from lfid.report.figures import save_figure
from lfid.published import PUBLISHED, PUBLISHED_LOSSES
from lfid.statistics import Side, compare, lenders, mean_std_text, side_from_results
from lfid.tasks import BALL, tier_of_setup
from lfid.train_config import VIDEO_CLASSIFIERS
from lfid.experiment.spec import FAMILY_SETS, recorded_families, replaces_models
from lfid.experiment.spec import SHORT as SETUP_NAMES  # within, cross, 2b-within, 2b-cross


ALL_FOLDS = 10  # the papers average over folds 0-9
RAND_NOTE = ("RAND is PHYRE's RandomAgent (the standard action order, the same for every task). "
             "A random order drawn per task (`random-shuffled`) gave 15.12 with seed 0 and "
             "14.86 over seeds 0-2 on within fold 0's 500 test tasks, against RAND's 13.44: "
             "seed 0 minus RAND is 1.68 [-0.35, 3.75], not distinguishable on one fold "
             "(`lfid compare`). RAND gives 13.34 on fold 5.")


def mean_std(values: Sequence[float], digits: int = 2, seeds: int = 1, folds: int = 1) -> str:
    """'m ± s (k of 10 folds)' over folds, s the sample std (n - 1); one fold
    gives the value and says so, all ten give 'm ± s'. With several seeds
    planned (``values`` then holds every evaluated seed of each of ``folds``
    folds) the spread is over all of them and the text says how many seeds
    ran, and of how many where some have not yet."""
    if not values:
        return "not run"
    text = (f"{values[0]:.{digits}f}" if len(values) == 1 else
            f"{np.mean(values):.{digits}f} ± {np.std(values, ddof=1):.{digits}f}")
    if seeds > 1:
        ran = round(len(values) / folds)
        count = f"{ran} seeds" if ran >= seeds else f"{ran} of {seeds} seeds"
        return f"{text} ({count}, {folds} of {ALL_FOLDS} folds)"
    if len(values) == 1:
        return f"{text} (1 of {ALL_FOLDS} folds)"
    return text if len(values) == ALL_FOLDS else f"{text} ({len(values)} of {ALL_FOLDS} folds)"


class ExperimentRecord:
    """One experiment's stored record: its CellRecords, indexed by (cell, setup)."""

    def __init__(self, path: Path):
        path = record_file(path)
        if not path.is_file():
            raise LfidError(f"{path} is not an experiment record; run `lfid experiment` first, "
                            f"or pass a record.json it wrote.")
        data = read_record(path)
        self.path = path
        self.experiment, self.scale = data["experiment"], data["scale"]
        self.records = [CellRecord.from_json(r) for r in data["records"]]
        self.tested_on = data.get("tested_on", "test")  # "dev": a tuning run (--tune)
        self.name = self.experiment["name"]
        # A cell run with several seeds is one row: its copies share a group.
        self.members = {}
        for cell in self.experiment["cells"]:
            self.members.setdefault(cell.get("group") or cell["id"], []).append(cell["id"])
        self.cells = [c for c in self.experiment["cells"] if (c.get("group") or c["id"]) == c["id"]]
        self.setups = [s for s in SETUP_NAMES if any(r.eval_setup == s for r in self.records)]

    def rows(self, cell: str, setup: str) -> list:
        """The records of a cell (every seed of its group) on one setup."""
        ids = self.members.get(cell, [cell])
        # By fold, then in the group's order (by seed): a side's seed i is
        # the same seed on every fold and in every cell of a ladder.
        return sorted((r for r in self.records if r.cell in ids and r.eval_setup == setup),
                      key=lambda r: (r.fold, ids.index(r.cell)))

    def seeds(self, cell: str) -> int:
        return len(self.members.get(cell, [cell]))

    def auccess(self, cell: str, setup: str) -> list:
        return [r.eval["auccess"] for r in self.rows(cell, setup) if r.eval is not None]

    def side(self, cell: str, setup: str, label: Optional[str] = None) -> Optional[Side]:
        """The cell's per-task credits on one setup (every seed and fold), from
        the evaluations the record points at; None if one is missing (a record
        moved without its store)."""
        rows = [r for r in self.rows(cell, setup) if r.eval is not None]
        results = [read_json(stored_path(self.path, r.eval["folder"]) / "results.json")
                   if r.eval.get("folder") else None for r in rows]
        if not rows or any(x is None or "tasks" not in x for x in results):
            return None
        return side_from_results(label or cell, results)


def _published(row: Optional[str], setup: str) -> str:
    return PUBLISHED[row].text(setup) if row else "–"


def _ranked(record: "ExperimentRecord", cell: str, setup: str) -> Optional[int]:
    """The candidates a test task ranked in this cell's evaluations on a setup."""
    counts = {r.eval["candidates"] for r in record.rows(cell, setup) if r.eval is not None}
    return counts.pop() if len(counts) == 1 else None


def _usual_ranks(record: "ExperimentRecord", setup: str) -> Optional[int]:
    """The candidates most of the setup's evaluated cells ranked."""
    counts = [r.eval["candidates"] for r in record.records
              if r.eval_setup == setup and r.eval is not None]
    return max(set(counts), key=counts.count) if counts else None


def _published_beside(row: Optional[str], setup: str, ranked: Optional[int]) -> str:
    """The published value, saying so where it ranked other candidates than ours."""
    text = _published(row, setup)
    value = PUBLISHED[row].value(setup) if row else None
    if value is not None and value.ranks is not None and ranked is not None \
            and value.ranks != ranked:
        text += f" (ranked {value.ranks:,} candidates; ours {ranked:,}: not the same protocol)"
    return text


def _scale_lines(record: ExperimentRecord) -> list:
    scale = record.scale
    lines = []
    for setup in record.setups:
        rows = [r for r in record.records if r.eval_setup == setup]
        trained = next((r for r in rows if r.train_tasks is not None), None)
        evaluated = next((r for r in rows if r.eval is not None), None)
        folds = sorted({r.fold for r in rows})
        parts = [f"preset `{scale['name']}`", f"{scale['model_preset']} models"]
        if trained:
            parts.append(f"{trained.resolution} px, {trained.train_tasks} train tasks")
        if evaluated:
            parts.append(f"{evaluated.eval['num_tasks']} {record.tested_on} tasks x "
                         f"{evaluated.eval['candidates']} candidates")
        parts.append(f"fold{'s' if len(folds) > 1 else ''} {', '.join(map(str, folds))} "
                     f"({len(folds)} of {ALL_FOLDS})")
        lines.append(f"- {SETUP_NAMES[setup]}: " + ", ".join(parts))
    families = families_line(record)
    return lines + ([f"- {families}"] if families else [])


def families_line(record: ExperimentRecord) -> Optional[str]:
    """The one line that says which families replaced the file's models, or
    None where the models ran as named."""
    name = recorded_families(record.scale)
    if not replaces_models(name, record.experiment.get("keep_models", False)):
        return None
    pairs = ", ".join(f"{old} -> {new}" for old, new in FAMILY_SETS[name]["models"].items())
    return (f"Model families: the `{name}` set ({pairs}, AD's classifier too); "
            + ("`--families transformers` trains the models as named."
               if _runs_as_named(record, FAMILY_SETS[name]["models"]) else
               "its cells set options of those models alone (the demo's deep stem), so "
               "they do not run as named."))


def _runs_as_named(record: ExperimentRecord, replaced: dict) -> bool:
    """Whether each cell's model config (AD's classifier's too) suits the
    model the file named, which the family set ``replaced`` (named -> run)
    swapped: the plan refuses the demo's deep stem on a ViT or TimeSformer."""
    from lfid.models import check_model_config

    named = {new: old for old, new in replaced.items()}
    for cell in record.experiment["cells"]:
        model, config = cell.get("model"), cell.get("model_config") or {}
        pairs = [(model, config)]
        if model == "ad":
            pairs.append((config.get("classifier"), config.get("classifier_config") or {}))
        try:
            for run, options in pairs:  # a record names the model run, a file the one named
                if run is not None:
                    check_model_config(named.get(run, run), options, "a cell")
        except LfidError:
            return False
    return True


def _main_table(record: ExperimentRecord) -> list:
    header = ["method"]
    for setup in record.setups:
        name = SETUP_NAMES[setup]
        header += [f"{name}: ours", f"{name}: published"]
    header += ["train s (all runs)", "eval s (all runs)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for cell in record.cells:
        values = [cell["label"]]
        for setup in record.setups:
            evaluated = {r.fold for r in record.rows(cell["id"], setup) if r.eval is not None}
            ours = (mean_std(record.auccess(cell["id"], setup), seeds=record.seeds(cell["id"]),
                             folds=len(evaluated))
                    if cell.get("evaluate", True)
                    else "no classifier")  # PredRNN alone: trained, not ranked
            ranked = _ranked(record, cell["id"], setup)
            if ranked is not None and ranked != _usual_ranks(record, setup):
                ours += f" (ranks {ranked:,})"
            values += [ours, _published_beside(cell.get("published"), setup, ranked)]
        rows = [r for s in record.setups for r in record.rows(cell["id"], s)]
        values += [f"{sum((r.train_seconds or 0) for r in rows):.0f}" if any(
                       r.train_seconds is not None for r in rows) else "–",
                   f"{sum(r.eval['seconds'] for r in rows if r.eval is not None):.0f}" if any(
                       r.eval is not None for r in rows) else "–"]
        lines.append("| " + " | ".join(values) + " |")
    for name in record.experiment.get("published_rows", []):
        row = PUBLISHED[name]
        values = [f"{name} ({row.mechanism})"]
        for setup in record.setups:
            values += ["–", _published(name, setup)]
        lines.append("| " + " | ".join(values + ["–", "–"]) + " |")
    return lines


def _frames_curve(record: ExperimentRecord, out_dir: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = [c for c in record.cells if c.get("model") in VIDEO_CLASSIFIERS]
    if not cells:
        return []
    figure, axis = plt.subplots(figsize=(4.2, 3.0))
    for setup, colour in zip(record.setups, ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")):
        points = [(c["num_frames"], record.auccess(c["id"], setup)) for c in cells]
        points = [(n, np.mean(v), np.std(v)) for n, v in points if v]
        if points:
            n, m, s = map(np.array, zip(*points))
            axis.errorbar(n, m, yerr=s, marker="o", color=colour, label=f"{SETUP_NAMES[setup]}: ours")
        published = [(c["num_frames"], PUBLISHED[c["published"]].value(setup)) for c in cells
                     if c.get("published")]
        published = [(n, v.mean) for n, v in published if v is not None]
        if published:
            axis.plot(*zip(*published), marker="s", linestyle="--", color=colour, alpha=0.6,
                      label=f"{SETUP_NAMES[setup]}: paper")
    axis.set_xscale("log", base=2)
    axis.set_xticks([1, 2, 4, 8], ["1", "2", "4", "8"])
    axis.set_xlabel("simulator frames seen (1 s apart)")
    axis.set_ylabel("AUCCESS")
    axis.legend(fontsize=6)
    path = save_figure(figure, f"{record.name}: AUCCESS against frames (GD)",
                       out_dir / f"{record.name}-frames.png")
    return ["", f"![AUCCESS against frames]({path.name})"]


def _losses_table(record: ExperimentRecord) -> list:
    lines = ["", "Test losses (paper Table 3): ours beside the published values.", "",
             "| schedule | setup | BCE: ours | BCE: published | dynamics: ours | "
             "dynamics: published |", "|---|---|---|---|---|---|"]
    for cell in record.cells:
        published = PUBLISHED_LOSSES.get(cell.get("published"))
        if published is None:
            continue
        for index, setup in enumerate(("ball_within_template", "ball_cross_template")):
            if setup not in record.setups:
                continue
            tests = [r.test for r in record.rows(cell["id"], setup) if r.test]
            ours = {k: mean_std([t[k] for t in tests if k in t], digits=4)
                    for k in ("bce", "dynamics")}
            lines.append(f"| {cell['label']} | {SETUP_NAMES[setup]} | {ours['bce']} | "
                         f"{published['bce'][index]:.4f} | {ours['dynamics']} | "
                         f"{published['dynamics'][index]:.4f} |")
    return lines


def _per_template(record: ExperimentRecord) -> list:
    lines = []
    # exp5's rungs have their own table (lfid.report.ladder); here the cells they degrade.
    cells = [c for c in record.cells if c.get("evaluate", True) and not c.get("degrade")]
    for setup in record.setups:
        per_cell = {}
        for cell in cells:
            rows = [r.eval["per_template"] for r in record.rows(cell["id"], setup) if r.eval is not None]
            per_cell[cell["id"]] = {t: np.mean([row[t] for row in rows if t in row])
                                    for t in sorted({t for row in rows for t in row})}
        templates = sorted({t for v in per_cell.values() for t in v})
        if not templates:
            continue
        lines += ["", f"Per-template AUCCESS, {SETUP_NAMES[setup]} (test templates, mean over "
                  "folds):", "", "| template | " + " | ".join(c["label"] for c in cells) + " |",
                  "|---|" + "---|" * len(cells)]
        for template in templates:
            values = [f"{per_cell[c['id']][template]:.1f}" if template in per_cell[c["id"]]
                      else "–" for c in cells]
            lines.append(f"| {template} | " + " | ".join(values) + " |")
    return lines


def _heatmaps(record: ExperimentRecord, out_dir: Path) -> list:
    lines = []
    for r in record.records:
        source = r.heatmaps and stored_path(record.path, r.heatmaps)
        if source and source.exists():
            name = f"{record.name}-{r.cell}-{SETUP_NAMES[r.eval_setup]}{r.fold}-heatmaps.png"
            if source.resolve() != (out_dir / name).resolve():
                shutil.copyfile(source, out_dir / name)
            lines += ["", f"Heat maps, {r.label}, {SETUP_NAMES[r.eval_setup]} fold "
                      f"{r.fold}: left, the actions that solve the task (red) among the valid "
                      f"ones (grey); right, the model's P(success) for each valid action (blue, "
                      f"darker = higher, shades spread over the task's range), red where above 0.8. Each dot is an action's ball position (x, y in "
                      f"scene pixels, origin bottom left).", "",
                      f"![heat maps]({name})"]
    return lines


def ordering_lines(record: ExperimentRecord) -> list:
    """Per setup, the evaluated cells from best to worst (mean ± std over
    their seeds, with the count), and for each neighbouring pair the verdict
    of ``lfid.statistics.compare``: the difference with its 95 % interval
    over seeds and test tasks (folds as strata), or "not distinguishable"."""
    lines = []
    for setup in record.setups:
        sides = []
        # exp5's rungs are compared with their own line (lfid.report.ladder).
        for cell in (c for c in record.cells if not c.get("degrade")):
            side = record.side(cell["id"], setup, cell["label"]) \
                if cell.get("evaluate", True) else None
            if side is not None:
                sides.append(side)
        sides.sort(key=lambda side: side.auccess(), reverse=True)
        if len(sides) < 2:
            continue
        folds = len(sides[0].credits)
        text = " > ".join(f"{side.label} {mean_std_text(side.seed_values())}" for side in sides)
        verdicts = [compare(a, b, borrow=lenders(a, sides) or lenders(b, sides)).verdict()
                    for a, b in zip(sides, sides[1:])]
        lines.append(f"- {SETUP_NAMES[setup]} ({folds} fold{'s' if folds > 1 else ''}; ± is the "
                     f"std over seeds of the fold mean): {text}")
        lines += [f"  - {verdict}" for verdict in verdicts]
    if lines:
        lines.append("  (95 % t intervals over seeds and test tasks, the two-way model of "
                     "lfid.statistics; a one-seed cell borrows the seed variance of its "
                     "family's multi-seed cells where they give 4 degrees of freedom, else its "
                     "interval covers tasks only.)")
    return lines


def experiment_section(record: ExperimentRecord, out_dir: Path, ordering: bool = True) -> list:
    """The Markdown lines of one experiment (figures written into ``out_dir``);
    ``ordering``: with the ordering lines under the table (the demo puts them
    at the top of its report instead)."""
    lines = [f"## {record.experiment['title']}", ""]
    if record.tested_on == "dev":
        lines += ["A tuning run (`--tune`): trained on the fold's train split and tested on its "
                  "dev split; the test split was not used.", ""]
    if record.experiment.get("question"):
        lines += [record.experiment["question"], ""]
    lines += _scale_lines(record) + [""] + _main_table(record)
    order = ordering_lines(record) if ordering else []
    if order:
        lines += ["", "The ordering (AUCCESS, best first), each neighbouring pair compared:", ""]
        lines += order
    # The note's figures are PHYRE-B's: a two-ball-only record goes without it.
    if (any(c.get("scorer") == "random" for c in record.cells)
            and any(tier_of_setup(s) == BALL for s in record.setups)):
        lines += ["", RAND_NOTE]
    train_s = sum((r.train_seconds or 0) for r in record.records)
    eval_s = sum(r.eval["seconds"] for r in record.records if r.eval is not None)
    lines += ["", f"Recorded compute, every cell, setup and fold above (shared cells counted in "
              f"each experiment): training {train_s:.0f} s, evaluation {eval_s:.0f} s."]
    figures = record.experiment.get("figures", [])
    if "frames_curve" in figures:
        lines += _frames_curve(record, out_dir)
    if "losses" in figures:
        lines += _losses_table(record)
    if "dynamics_ladder" in figures:
        from lfid.report.ladder import ladder_section

        lines += ladder_section(record, out_dir)
    lines += _heatmaps(record, out_dir)
    lines += _per_template(record)
    return lines


def write_report(record_paths: Sequence[Path], out_md: Path) -> Path:
    """Render the experiments' records into one Markdown file (figures beside it)."""
    if not record_paths:
        raise LfidError("No experiment records to report on; run `lfid experiment` first.")
    out_md = Path(out_md)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# lfid: experiments report", "",
             "Our AUCCESS beside the published values (those of the `ball` tier, PHYRE-B; the "
             "two-ball setups, 2b-within and 2b-cross, have none here). Published values "
             "are means over folds 0-9 at the paper's scale; ours are at the scale listed under "
             "each experiment, so at preset `cpu` they check the pipeline, not the paper's "
             "numbers.", ""]
    records = [ExperimentRecord(path) for path in record_paths]
    for record in records:
        lines += experiment_section(record, out_md.parent) + [""]
    lines += sources_section(records)
    out_md.write_text("\n".join(lines))
    return out_md


def sources_section(records: Sequence[ExperimentRecord]) -> list:
    """Where each published value set beside ours was printed, and which
    could not be checked in that source here."""
    used = dict.fromkeys(name for record in records for name in (
        [c.get("published") for c in record.cells] + list(record.experiment.get("published_rows", [])))
        if name)
    if not used:
        return []
    lines = ["## Sources of the published values", ""]
    for name in used:
        for source in PUBLISHED[name].sources:
            state = "" if source.checked else (" Not checkable here: it stands unverified.")
            lines.append(f"- {name}, {source.name}: {source.reference}.{state}")
    return lines + [""]
