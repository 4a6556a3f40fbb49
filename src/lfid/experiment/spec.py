"""What an experiment is: scales, cells and experiment files, validated on creation.

An experiment file (``configs/experiments/*.yaml``) lists *cells*: a baseline
(``scorer: random``) or a model that is trained and evaluated (``model:``).
A *scale* (``cpu`` or ``paper``) fixes what every cell shares: the task
subset, the data presets, the model and training recipes and the number of
candidates. ``experiment_from_dict`` expands a cell's seeds and exp5's
ladder into cells of their own. Nothing here touches the store, the
simulator or torch: ``lfid.experiment.plan`` turns an experiment into stages.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Optional

from lfid.errors import LfidError
from lfid.experiment.resources import Resources
from lfid.files import read_yaml
from lfid.published import PUBLISHED
from lfid.scorers import scorer_entry, scorer_names
from lfid.tasks import (EVAL_SETUPS, FOLDS, first_per_template, get_fold, template_of)
from lfid.train_config import AD_CLASSIFIER, INPUTS, TRAIN_PRESETS, VIDEO_CLASSIFIERS, TrainConfig

SETUP_ALIASES = {"within": "ball_within_template", "cross": "ball_cross_template",
                 "2b-within": "two_balls_within_template", "2b-cross": "two_balls_cross_template"}
# The papers train on 80% of the tasks: the fold's train and dev splits. In
# the cross-template setup, phyre's dev split is 4 whole templates, so
# training on train alone would see 16 of the 20 training templates. No run
# here needs a dev loss (the test losses of Table 3 come from the test split).
TRAIN_SPLIT = "train+dev"
# Tuning a recipe (``holdout="dev"``): train on the train split alone and
# test on the dev split, so the fold's test tasks are never looked at.
HOLDOUTS = {"test": (TRAIN_SPLIT, "test"), "dev": ("train", "dev")}
# What a cell may change of its scale's data preset (frames follow the cell).
DATA_OVERRIDES = ("num_actions", "positives", "negatives", "resolution", "seed", "near_solved",
                  "near_sigma")
SHORT = {setup: short for short, setup in SETUP_ALIASES.items()}
# The model families a scale trains for a cell's ``model`` (the paper's
# names), per family set: the paper's transformers as named, or convolutional
# networks, which learn from the CPU miniature's little data where tiny
# transformers from random init do not (docs/cpu-miniature.md). Each set
# also says how a cell's label names the family it trains.
FAMILY_SETS = {
    "transformers": {"models": {}, "labels": {}},
    "cnn": {"models": {"vit": "pixel-resnet", "timesformer": "video-resnet"},
            "labels": {"ViT": "pixel ResNet", "TimeSformer": "video CNN"}},
}
FIGURES = ("frames_curve", "losses", "dynamics_ladder")
REGIMES = ("test", "train")  # exp5: degraded at test only, or in training and test

# An experiment file is a few kilobytes; anything larger is not one.
MAX_EXPERIMENT_BYTES = 1024 * 1024


@dataclass(frozen=True)
class Scale:
    """What a preset fixes for every cell of an experiment.

    train_tasks, test_tasks: about this many tasks of the fold's train / test
        split, spread evenly over its templates (the first N of each, N =
        tasks // templates: within-template splits hold 25 templates, a
        cross-template test split 5); None = the whole split.
    image_data, clip_data, scene_data: data presets (``lfid.data.build.PRESETS``)
        for cells that read first frames / clips / scenes and actions (DQN);
        equal presets share one dataset.
    test_samples: solved and unsolved actions per test task (each) in the test
        dataset that the test losses (paper Table 3) are measured on, drawn
        from the first ``candidates`` actions.
    templates: keep only these templates (None = all 25).
    num_actions: standard actions per task in the status cache and datasets
        (None = the data preset's).
    folds: the folds run when the command line names none (None = the
        experiment file's, the CPU default); the paper averages folds 0-9.
    heatmap_actions: the first N standard actions a heat map draws, each
        simulated and scored (10,000 per task: a few minutes on a laptop).
    families: the family set (``FAMILY_SETS``) its cells train: "cnn" trains
        the pixel ResNet for a cell's ViT and the video CNN for its TimeSformer
        (AD's classifier too), "transformers" the models as named.
    train_resources: what each training run asks of a machine (a Ray task's
        or Slurm job's GPUs, cores, memory and hours).
    """

    name: str
    train_tasks: Optional[int]
    test_tasks: Optional[int]
    candidates: int
    image_data: str
    clip_data: str
    test_samples: int
    model_preset: str
    train_preset: str
    templates: Optional[tuple] = None
    num_actions: Optional[int] = None
    folds: Optional[tuple] = None
    scene_data: str = "cpu-scene"
    heatmap_actions: int = 10_000
    families: str = "transformers"
    train_resources: Resources = Resources(cpus=2, memory_gb=8, hours=4)

    def __post_init__(self):
        if self.families not in FAMILY_SETS:
            raise LfidError(f"Scale {self.name}: families must be one of "
                            f"{', '.join(FAMILY_SETS)}, got {self.families!r}.")
        if not isinstance(self.heatmap_actions, int) or not 1 <= self.heatmap_actions <= 100_000:
            raise LfidError(f"Scale {self.name}: heatmap_actions must be from 1 to 100000, "
                            f"got {self.heatmap_actions!r}.")
        for name in ("train_tasks", "test_tasks", "num_actions"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise LfidError(f"Scale {self.name}: {name} must be a positive integer or None, "
                                f"got {value!r}.")
        if not isinstance(self.candidates, int) or not 1 <= self.candidates <= 100_000:
            raise LfidError(f"Scale {self.name}: candidates must be from 1 to 100000, "
                            f"got {self.candidates!r}.")


SCALES = {
    # Laptop scale (the CPU miniature): tiny models at 64 px on about 250
    # train and 50 test tasks (within: 10 and 2 of each template); LfI cells
    # read every simulated action's first frame (cpu-lfi), LfD cells clips
    # of every solved action and a sample of the rest (cpu-lfd).
    # Its ViT and TimeSformer cells train the pixel ResNet and the video CNN
    # (families "cnn"): on fold 0's dev split they put LfI and GD-8 about 10
    # points apart where the tiny transformers' gap is within their seed
    # spread (docs/cpu-miniature.md); --families transformers trains them.
    "cpu": Scale("cpu", train_tasks=250, test_tasks=50, candidates=1000,
                 image_data="cpu-lfi", clip_data="cpu-lfd", test_samples=20, model_preset="cpu",
                 train_preset="cpu", families="cnn"),
    # The paper's scale: every task of the fold, 224 px, pretrained models,
    # 10,000 candidates, the authors' data presets (100k-action cache), all
    # ten folds.
    "paper": Scale("paper", train_tasks=None, test_tasks=None, candidates=10_000,
                   image_data="paper-lfi", clip_data="paper-lfd", test_samples=10,
                   model_preset="paper", train_preset="paper", folds=FOLDS,
                   scene_data="paper-dqn",
                   # A paper run fits one 80 GB GPU in a day (docs/paper-scale.md).
                   train_resources=Resources(gpus=1, cpus=8, memory_gb=64, hours=24)),
}


@dataclass(frozen=True)
class Cell:
    """One row of an experiment's table.

    scorer: a registered scorer, nothing trained (``lfid.scorers``, outside
        packages' too): "random" (PHYRE's RandomAgent, the standard order),
        "random-shuffled" (a seeded order per task) or "mem" (PHYRE's MEM:
        each candidate ranked by how often it solved the training tasks, per
        template where the test templates were trained on; from the status
        cache of the training tasks); otherwise ``model``.
    published: the row of ``lfid.published.PUBLISHED`` to set beside it.
    train: per scale name, TrainConfig fields that override the scale's recipe.
    data: per scale name, sampling fields of DataConfig (``DATA_OVERRIDES``)
        that override the scale's data preset for this cell's datasets
        (test datasets never take near-solved samples).
    predictor_from: the id of an earlier cell whose trained run is this
        cell's ``pretrained`` predictor (the serial AD schedule).
    evaluate: False for a cell that has no logit to rank by (PredRNN alone).
    heatmaps: draw P(success | action) maps for the report (image scorers).
    degrade: exp5's rung of a GD clip cell, {kind, level, regime, seed}
        (``lfid.degrade.Degradation`` plus regime "test": trained on true
        clips, the same run as the undegraded cell, tested on degraded ones;
        "train": trained and tested on degraded clips).
    seeds: train (or shuffle) the cell once per seed: the file's cell is
        expanded into copies (``expand_seeds``) whose ``group`` is its id,
        and the report gives their mean and spread.
    ranks: per scale name, per setup (within, cross, 2b-within, 2b-cross),
        the candidates a test task ranks where the cell's protocol differs
        from the scale's (PHYRE's DQN ranks 1,000 on ball cross and 100,000
        on both two-ball setups; its MEM re-ranks 1,000, 100,000 on two-ball
        within: ``dqn_ranks`` and ``mem_ranks`` of its agents/run_experiment.py).
    online: per setup, what makes the cell an online agent there (``lfid.online``),
        and the cell runs on those setups alone: a DQN cell's fine-tune iterations
        (DQN-O; PHYRE: 5 on both cross setups), a mem cell's test-simulation
        weight (MEM-O; PHYRE: 10 on ball cross, 1 on two-ball cross); its
        ``dqn_onlines`` and ``mem_onlines``. It trains what the same cell without
        ``online`` trains, so the offline cell's runs are reused.
    """

    id: str
    label: str
    published: Optional[str] = None
    scorer: Optional[str] = None
    seed: int = 0
    model: Optional[str] = None
    input: str = "image"
    num_frames: int = 1
    model_config: dict = field(default_factory=dict)
    train: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
    predictor_from: Optional[str] = None
    evaluate: bool = True
    heatmaps: bool = False
    degrade: Optional[dict] = None
    seeds: tuple = ()
    group: Optional[str] = None
    ranks: dict = field(default_factory=dict)
    online: dict = field(default_factory=dict)

    def __post_init__(self):
        if (self.scorer is None) == (self.model is None):
            raise LfidError(f"Cell {self.id!r} needs exactly one of scorer (a baseline) or model.")
        if self.input not in INPUTS:
            raise LfidError(f"Cell {self.id!r}: input must be one of {', '.join(INPUTS)}, got "
                            f"{self.input!r}.")
        if self.scorer is not None and self.scorer not in scorer_names():
            raise LfidError(f"Cell {self.id!r}: the registered scorers are "
                            f"{', '.join(scorer_names())}, got {self.scorer!r}.")
        if self.published is not None and self.published not in PUBLISHED:
            raise LfidError(f"Cell {self.id!r}: no published row {self.published!r}; choose one "
                            f"of: {', '.join(PUBLISHED)}.")
        unknown = sorted(set(self.train) - set(TRAIN_PRESETS))
        if unknown:
            raise LfidError(f"Cell {self.id!r}: train overrides for unknown scale {unknown[0]!r}; "
                            f"use {' or '.join(TRAIN_PRESETS)}.")
        names = {f.name for f in fields(TrainConfig)}
        for scale, overrides in self.train.items():
            bad = sorted(set(overrides) - names)
            if bad:
                raise LfidError(f"Cell {self.id!r}: {bad[0]!r} is not a training option.")
        for scale, overrides in self.data.items():
            if scale not in TRAIN_PRESETS:
                raise LfidError(f"Cell {self.id!r}: data overrides for unknown scale {scale!r}; "
                                f"use {' or '.join(TRAIN_PRESETS)}.")
            bad = sorted(set(overrides) - set(DATA_OVERRIDES))
            if bad:
                raise LfidError(f"Cell {self.id!r}: {bad[0]!r} is not a data option; choose from "
                                f"{', '.join(DATA_OVERRIDES)}.")
        if (not isinstance(self.seeds, (list, tuple))
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                           for v in self.seeds)
                or len(set(self.seeds)) != len(self.seeds)):
            raise LfidError(f"Cell {self.id!r}: seeds must be a list of distinct "
                            f"non-negative integers, got {self.seeds!r}.")
        for scale, per_setup in self.ranks.items():
            if scale not in TRAIN_PRESETS or not isinstance(per_setup, dict) or not all(
                    setup in SETUP_ALIASES and isinstance(n, int) and not isinstance(n, bool)
                    and 1 <= n <= 100_000 for setup, n in per_setup.items()):
                raise LfidError(f"Cell {self.id!r}: ranks maps a scale ({' or '.join(TRAIN_PRESETS)}) "
                                f"to {{setup: candidates from 1 to 100000}} for the setups "
                                f"{', '.join(SETUP_ALIASES)}, got {self.ranks!r:.80}.")
        if self.online:
            self._check_online()
        if self.seeds and self.scorer == "random":
            raise LfidError(f"Cell {self.id!r}: PHYRE's RandomAgent has no seed; use "
                            f"random-shuffled for seeded random orders.")
        if self.degrade is not None:
            self.degradation  # validates kind, level and seed
            if self.degrade.get("regime") not in REGIMES:
                raise LfidError(f"Cell {self.id!r}: degrade needs a regime, test or train.")
            if self.input != "clip" or self.model not in VIDEO_CLASSIFIERS or self.num_frames < 2:
                raise LfidError(f"Cell {self.id!r}: only a video classifier "
                                f"({', '.join(VIDEO_CLASSIFIERS)}) on 2 or more simulator "
                                f"frames can be degraded.")

    def _check_online(self) -> None:
        if not isinstance(self.online, dict) or not all(s in SETUP_ALIASES for s in self.online):
            raise LfidError(f"Cell {self.id!r}: online maps setups ({', '.join(SETUP_ALIASES)}) "
                            f"to a number, got {self.online!r:.80}.")
        if self.scorer is not None and scorer_entry(self.scorer).online:
            if not all(isinstance(w, (int, float)) and not isinstance(w, bool) and 0 < w <= 1000
                       for w in self.online.values()):
                raise LfidError(f"Cell {self.id!r}: a {self.scorer} cell's online values are "
                                f"numbers from 0 to 1000 (MEM-O: the test-simulation weight), "
                                f"got {self.online!r:.80}.")
        elif self.model == "dqn":
            if not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 1000
                       for n in self.online.values()):
                raise LfidError(f"Cell {self.id!r}: a dqn cell's online values are fine-tune "
                                f"iterations from 1 to 1000 (DQN-O), got {self.online!r:.80}.")
        else:
            raise LfidError(f"Cell {self.id!r}: only online scorers (mem: MEM-O) and dqn cells "
                            f"(DQN-O) learn online.")

    def online_value(self, eval_setup: str):
        """The cell's online setting on a setup (full name); None where it is offline."""
        return self.online.get(SHORT[eval_setup])

    def runs_on(self, eval_setup: str) -> bool:
        """An online cell runs on the setups its ``online`` names; any other on all."""
        return not self.online or self.online_value(eval_setup) is not None

    @property
    def degradation(self):
        """The cell's ``lfid.degrade.Degradation`` (None if it has none)."""
        from lfid.degrade import Degradation

        if self.degrade is None:
            return None
        extra = sorted(set(self.degrade) - {"kind", "level", "seed", "regime"})
        if extra:
            raise LfidError(f"Cell {self.id!r}: degrade has unknown key {extra[0]!r}; the keys "
                            f"are kind, level, regime and seed.")
        return Degradation(self.degrade.get("kind"), self.degrade.get("level"),
                           self.degrade.get("seed", 0))


@dataclass(frozen=True)
class Experiment:
    """An experiment file, validated on creation.

    published_rows: rows of published values only (exp1's LfD baselines).
    figures: extra report parts: frames_curve (AUCCESS against frames),
        losses (paper Table 3), dynamics_ladder (exp5: AUCCESS against
        dynamics error); heat maps come from cells with ``heatmaps``.
    ladder: exp5's ladder (``expand_ladder``) as the file gave it; its cells
        are in ``cells``.
    keep_models: the file compares model families by name (exp4, the tuning
        files), so a scale's family set (``Scale.families``) leaves its
        cells' models as they are.
    scales: the scales the file is written for (the demo's 32 px cells set
        options of the cpu scale's CNNs); () = every scale.
    test_losses: each trained cell also measures its losses on a few labelled
        test samples at the end of its training (paper Table 3, the figure
        ``losses``). Those samples need the test tasks' status cache and a
        test dataset; the demo, which shows no losses, leaves them out.
    """

    name: str
    title: str
    question: str
    setups: tuple
    folds: tuple
    cells: tuple
    published_rows: tuple = ()
    figures: tuple = ()
    ladder: Optional[dict] = None
    keep_models: bool = False
    scales: tuple = ()
    test_losses: bool = True

    def __post_init__(self):
        unknown = [s for s in self.scales if s not in SCALES]
        if unknown:
            raise LfidError(f"Experiment {self.name}: scales are some of {', '.join(SCALES)}, "
                            f"got {unknown[0]!r:.40}.")
        if not isinstance(self.keep_models, bool):
            raise LfidError(f"Experiment {self.name}: keep_models is true or false, got "
                            f"{self.keep_models!r}.")
        if not isinstance(self.test_losses, bool):
            raise LfidError(f"Experiment {self.name}: test_losses is true or false, got "
                            f"{self.test_losses!r:.40}.")
        if "losses" in self.figures and not self.test_losses:
            raise LfidError(f"Experiment {self.name}: the figure losses shows the test losses, "
                            f"which test_losses: false leaves out.")
        for setup in self.setups:
            if setup not in EVAL_SETUPS:
                raise LfidError(f"Experiment {self.name}: unknown setup {setup!r}; use within, "
                                f"cross, 2b-within or 2b-cross.")
        bad = [f for f in self.folds if f not in FOLDS]
        if bad:
            raise LfidError(f"Experiment {self.name}: fold {bad[0]!r} is not 0..9.")
        seen = set()
        for cell in self.cells:
            if cell.id in seen:
                raise LfidError(f"Experiment {self.name}: two cells are called {cell.id!r}.")
            if cell.predictor_from is not None and cell.predictor_from not in seen:
                raise LfidError(f"Cell {cell.id!r} takes its predictor from {cell.predictor_from!r}, "
                                f"which must be an earlier cell.")
            seen.add(cell.id)
        for row in self.published_rows:
            if row not in PUBLISHED:
                raise LfidError(f"Experiment {self.name}: no published row {row!r}.")
        for figure in self.figures:
            if figure not in FIGURES:
                raise LfidError(f"Experiment {self.name}: unknown figure {figure!r}; choose from "
                                f"{', '.join(FIGURES)}.")


def recorded_families(scale: dict) -> str:
    """The family set of a stored record's ``scale``; records written before
    family sets trained the models as named."""
    return scale.get("families", "transformers")


def replaces_models(families: str, keep_models: bool) -> bool:
    """Whether a family set changes the models of an experiment (one with
    ``keep_models`` keeps them)."""
    return bool(FAMILY_SETS[families]["models"]) and not keep_models


def applies_families(experiment: Experiment, scale: Scale) -> bool:
    """Whether the scale's family set changes this experiment's models."""
    return replaces_models(scale.families, experiment.keep_models)


def with_families(experiment: Experiment, scale: Scale) -> Experiment:
    """The experiment with each cell's model replaced by the scale's family
    for it (``Scale.families``), its label saying so: a ViT cell trains
    the pixel ResNet under "cnn", a TimeSformer cell the video CNN, and an
    AD cell that names no classifier gets the video CNN as its classifier."""
    if not applies_families(experiment, scale):
        return experiment
    family_set = FAMILY_SETS[scale.families]
    models = family_set["models"]

    def relabel(label: str) -> str:
        for old, new in family_set["labels"].items():
            label = label.replace(old, new)
        return label

    cells = []
    for cell in experiment.cells:
        if cell.model in models:
            cell = replace(cell, model=models[cell.model], label=relabel(cell.label))
        elif cell.model == "ad" and "classifier" not in cell.model_config:
            cell = replace(cell, model_config={**cell.model_config,
                                               "classifier": models.get(AD_CLASSIFIER,
                                                                        AD_CLASSIFIER)},
                           label=relabel(cell.label))
        cells.append(cell)
    return replace(experiment, cells=tuple(cells))


def setup_names(values) -> tuple:
    return tuple(SETUP_ALIASES.get(v, v) for v in values)


LADDER_KEYS = ("of", "lfi", "reference", "kinds", "regimes", "seeds")


def expand_ladder(ladder: dict, cells: list, source: str) -> list:
    """exp5's cells from its ladder: for every seed, kind, level and regime a
    copy of the GD cell ``of`` with that ``degrade``; for seeds other than
    the cells' own, copies of ``of``, of the no-dynamics cell ``lfi`` and of
    the ``reference`` cell trained with that seed (ids suffixed
    ``-s<seed>``), so each seed has its own 0-error point and lines.

    ladder: {of: the GD cell, lfi: the same model on the first frame alone
        (the line the crossing is read against), reference: another cell
        drawn for reference (optional), kinds: {kind: [levels]},
        regimes: [test, train], seeds: [0, ...]}.
    """
    if not isinstance(ladder, dict):
        raise LfidError(f"{source}: ladder must be a mapping with of, lfi and kinds.")
    bad = sorted(set(ladder) - set(LADDER_KEYS))
    if bad:
        raise LfidError(f"{source}: ladder has unknown key {bad[0]!r}; the keys are "
                        f"{', '.join(LADDER_KEYS)}.")
    by_id = {c.id: c for c in cells}
    for key in ("of", "lfi") + (("reference",) if "reference" in ladder else ()):
        if ladder.get(key) not in by_id:
            raise LfidError(f"{source}: ladder {key} must name a cell of the file, got "
                            f"{ladder.get(key)!r}.")
    base, lfi = by_id[ladder["of"]], by_id[ladder["lfi"]]
    lines = [lfi] + ([by_id[ladder["reference"]]] if "reference" in ladder else [])
    kinds = ladder.get("kinds")
    if not isinstance(kinds, dict) or not kinds:
        raise LfidError(f"{source}: ladder kinds must map a kind to its levels, e.g. "
                        f"perturb: [0.01, 0.05].")
    out = []
    for seed in ladder.get("seeds", [base.seed]):
        suffix = "" if seed == base.seed else f"-s{seed}"
        if suffix:
            # In the group of the file's cell: the report's rows are over seeds.
            out += [replace(cell, id=cell.id + suffix, label=f"{cell.label}, seed {seed}",
                            seed=seed, heatmaps=False, group=cell.id)
                    for cell in lines + [base]]
        # Regime first: the test regime (scoring only) gives the whole curve
        # before the first rung is trained.
        for regime in ladder.get("regimes", list(REGIMES)):
            for kind, levels in kinds.items():
                for level in levels:
                    where = "tested" if regime == "test" else "trained and tested"
                    rung = f"{base.id}-{kind}-{level:g}-{regime}"
                    out.append(replace(
                        base, id=rung + suffix,
                        label=f"{base.label}, {kind} {level:g}, {where} degraded"
                              + (f", seed {seed}" if suffix else ""),
                        published=None, seed=seed, heatmaps=False, group=rung,
                        degrade={"kind": kind, "level": level, "regime": regime, "seed": seed}))
    return out


def expand_seeds(cells: list) -> list:
    """Every cell with ``seeds`` as one copy per seed, all in the group of
    the file's id: the first keeps the id (and the heat maps), the others
    are ``<id>-s<seed>``. A copy takes its predictor (``predictor_from``)
    from the same seed's copy where that cell has seeds too."""
    copies = {}  # (file id, seed) -> copy id
    out = []
    for cell in cells:
        if not cell.seeds:
            out.append(cell)
            continue
        for index, seed in enumerate(cell.seeds):
            copy_id = cell.id if index == 0 else f"{cell.id}-s{seed}"
            copies[(cell.id, seed)] = copy_id
            predictor = copies.get((cell.predictor_from, seed), cell.predictor_from)
            out.append(replace(cell, id=copy_id, seed=int(seed), seeds=(), group=cell.id,
                               heatmaps=cell.heatmaps and index == 0, predictor_from=predictor))
    return out


_LISTS_OF = {"setups": str, "folds": int, "published_rows": str, "figures": str, "scales": str}


def experiment_from_dict(data: dict, source: str) -> Experiment:
    """An Experiment from a parsed YAML mapping; errors name ``source``.
    Every key is checked against the Experiment and Cell fields' types
    (``lfid.validate``) before a cell is made."""
    from lfid.validate import dataclass_from_json

    if not isinstance(data, dict):
        raise LfidError(f"{source} must hold a mapping with name, title and cells.")
    known = {f.name for f in fields(Experiment)}
    unknown = sorted(str(k) for k in set(data) - known)
    if unknown:
        raise LfidError(f"{source}: unknown key {unknown[0]!r}; the keys are {', '.join(sorted(known))}.")
    missing = [k for k in ("name", "title", "cells") if k not in data]
    if missing:
        raise LfidError(f"{source} lacks the key {missing[0]!r}.")
    if not isinstance(data["cells"], list) or not data["cells"]:
        raise LfidError(f"{source}: cells must be a list of cells, each with an id and a label.")
    for key, kind in _LISTS_OF.items():
        value = data.get(key, [])
        if not isinstance(value, list) or not all(
                isinstance(v, kind) and not isinstance(v, bool) for v in value):
            raise LfidError(f"{source}: {key} must be a list of "
                            f"{'names' if kind is str else 'integers'}, got {value!r:.60}.")
    for key in ("name", "title", "question"):
        if key in data and not isinstance(data[key], str):
            raise LfidError(f"{source}: {key} must be text, got {data[key]!r:.60}.")
    if data.get("ladder") is not None and not isinstance(data["ladder"], dict):
        raise LfidError(f"{source}: ladder must be a mapping, got {data['ladder']!r:.60}.")
    cells = []
    for item in data["cells"]:
        if not isinstance(item, dict) or not isinstance(item.get("id"), str) \
                or not isinstance(item.get("label"), str):
            raise LfidError(f"{source}: every cell needs an id and a label (text).")
        cells.append(dataclass_from_json(Cell, item, f"{source}: cell {item['id']!r:.40}"))
    cells = expand_seeds(cells)
    if data.get("ladder") is not None:
        try:
            cells += expand_ladder(data["ladder"], cells, source)
        except (TypeError, ValueError, KeyError, AttributeError) as error:
            raise LfidError(f"{source}: the ladder is malformed ({str(error)[:120]}).") from None
    experiment = {"name": data["name"], "title": data["title"],
                  "question": data.get("question", ""),
                  "setups": setup_names(data.get("setups", ["within"])),
                  "folds": data.get("folds", [0]), "cells": cells,
                  "published_rows": data.get("published_rows", []),
                  "figures": data.get("figures", []), "ladder": data.get("ladder"),
                  "keep_models": data.get("keep_models", False),
                  "scales": data.get("scales", []),
                  "test_losses": data.get("test_losses", True)}
    return dataclass_from_json(Experiment, experiment, source)


def experiments_folder() -> Path:
    """configs/experiments of this checkout (lfid is installed editable)."""
    return Path(__file__).resolve().parents[3] / "configs" / "experiments"


def experiment_file(name: str) -> Path:
    """The file in configs/experiments that ``name`` names: its stem
    ("tune-video"), or a prefix of one stem only ("exp2" -> exp2-gd-frames)."""
    folder = experiments_folder()
    exact = folder / f"{name}.yaml"
    if exact.exists():
        return exact
    candidates = sorted(folder.glob(f"{name}*.yaml"), key=lambda p: p.stem)
    if len(candidates) == 1:
        return candidates[0]
    if candidates:
        raise LfidError(f"Experiment name {name!r} begins {len(candidates)} files "
                        f"({', '.join(p.stem for p in candidates)}); pass one of them in full.")
    names = ", ".join(sorted(p.stem for p in folder.glob("*.yaml")))
    raise LfidError(f"No experiment file {name!r}; pass a YAML path or one of: {names}.")


def load_experiment(path_or_name: str) -> Experiment:
    """An experiment from a YAML path, or a name in configs/experiments (exp1 ... exp4, demo)."""
    path = Path(path_or_name)
    if not path.exists():
        path = experiment_file(path_or_name)
    return experiment_from_dict(read_yaml(path, MAX_EXPERIMENT_BYTES, "experiment file"),
                                str(path))


def spread_over_templates(task_ids, total: Optional[int],
                          templates: Optional[tuple] = None) -> Optional[tuple]:
    """About ``total`` of ``task_ids``: the first total // T of each of their
    T templates (of ``templates`` where given); None where both are None
    (the whole split)."""
    if total is None and templates is None:
        return None
    present = {template_of(t) for t in task_ids}
    chosen = present if templates is None else present & set(templates)
    if not chosen:
        raise LfidError(f"None of the templates {', '.join(templates)} is in this split.")
    count = None if total is None else max(1, total // len(chosen))
    return first_per_template(task_ids, count, chosen)


def folds_to_run(experiment: Experiment, scale: Scale, folds: Optional[tuple] = None) -> tuple:
    """The folds named on the command line, else the scale's (paper: 0-9),
    else the experiment file's (the CPU default)."""
    return tuple(folds) if folds else (scale.folds or experiment.folds)


def candidates_of(cell: Cell, scale: Scale, eval_setup: str) -> int:
    """The candidates a test task ranks for this cell on this setup: the
    cell's own rank size at this scale where it sets one, else the scale's."""
    return cell.ranks.get(scale.name, {}).get(SHORT[eval_setup], scale.candidates)


def fold_tasks(scale: Scale, eval_setup: str, fold: int, holdout: str = "test") -> tuple:
    """(training tasks, test tasks) of a setup and fold at this scale, each
    None where the scale takes the whole split; read once per fold from the
    shipped fold lists."""
    train_split, test_split = HOLDOUTS[holdout]
    split = get_fold(eval_setup, fold)
    return (spread_over_templates(split.split(train_split), scale.train_tasks, scale.templates),
            spread_over_templates(split.split(test_split), scale.test_tasks, scale.templates))
