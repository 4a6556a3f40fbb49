"""Experiments: the paper's four, one YAML file each, run cell by cell.

An experiment file (``configs/experiments/*.yaml``) lists *cells*: a baseline
(``scorer: random``) or a model that is trained and evaluated (``model:``).
A *scale* (``cpu`` or ``paper``) fixes what every cell shares: the task
subset, the data presets, the model and training recipes and the number of
candidates. For each eval setup and fold a model cell chains

    status cache -> datasets (train; test for the losses) -> train -> evaluate

Every artifact lives in a store folder named by a hash of the config that
made it (``<home>/store``), so a cell that two experiments share (exp1's and
exp4's ViT) is trained once, and a rerun finds everything done. Each stage
resumes by itself (the cache per task, a dataset per shard, training from its
checkpoint, evaluation per task), so an interrupted experiment, run again,
finishes only what is missing. The experiment's record (``record.json``)
holds everything the report shows, so ``lfid report`` renders from stored
results alone.
"""

from __future__ import annotations

import hashlib
import json
import time
from contextlib import contextmanager

import numpy as np
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Callable, Optional

from lfid.data.build import build_dataset, choose_actions, preset as data_preset, sampling_key
from lfid.data.layout import task_folder
from lfid.data.codec import PLANNING_RATIO
from lfid.data.cache import StatusCache, build_status_cache
from lfid.errors import LfidError
from lfid.evaluate import (NEEDS_FIRST_FRAMES, NEEDS_ROLLOUTS, RESULTS_NAME, EvalConfig,
                           RandomScorer, ShuffledRandomScorer, evaluate)
from lfid.metrics import MAX_ATTEMPTS
from lfid.files import read_json, write_json_atomic
from lfid.locks import claim
from lfid.report.published import PUBLISHED
from lfid.sim.simulator import Simulator
from lfid.tasks import (EVAL_SETUPS, FOLDS, first_per_template, get_fold, group_by_template,
                        template_of)
from lfid.train import TRAIN_PRESETS, TrainConfig, preset_config, train
from lfid.version import code_version

SETUP_ALIASES = {"within": "ball_within_template", "cross": "ball_cross_template"}
BASELINES = ("random", "random-shuffled")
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
SHORT = {"ball_within_template": "within", "ball_cross_template": "cross"}
FIGURES = ("frames_curve", "losses", "dynamics_ladder")
REGIMES = ("test", "train")  # exp5: degraded at test only, or in training and test
RECORD = "record.json"


@dataclass(frozen=True)
class Scale:
    """What a preset fixes for every cell of an experiment.

    train_tasks, test_tasks: about this many tasks of the fold's train / test
        split, spread evenly over its templates (the first N of each, N =
        tasks // templates: within-template splits hold 25 templates, a
        cross-template test split 5); None = the whole split.
    image_data, clip_data: data presets (``lfid.data.build.PRESETS``) for cells
        that read first frames / clips; equal presets share one dataset.
    test_samples: solved and unsolved actions per test task (each) in the test
        dataset that the test losses (paper Table 3) are measured on, drawn
        from the first ``candidates`` actions.
    templates: keep only these templates (None = all 25).
    num_actions: standard actions per task in the status cache and datasets
        (None = the data preset's).
    folds: the folds run when the command line names none (None = the
        experiment file's, the CPU default); the paper averages folds 0-9.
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

    def __post_init__(self):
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
    "cpu": Scale("cpu", train_tasks=250, test_tasks=50, candidates=1000,
                 image_data="cpu-lfi", clip_data="cpu-lfd", test_samples=20, model_preset="cpu",
                 train_preset="cpu"),
    # The paper's scale: every task of the fold, 224 px, pretrained models,
    # 10,000 candidates, the authors' data presets (100k-action cache), all
    # ten folds.
    "paper": Scale("paper", train_tasks=None, test_tasks=None, candidates=10_000,
                   image_data="paper-lfi", clip_data="paper-lfd", test_samples=10,
                   model_preset="paper", train_preset="paper", folds=FOLDS),
}


@dataclass(frozen=True)
class Cell:
    """One row of an experiment's table.

    scorer: a baseline (nothing trained): "random" (PHYRE's RandomAgent, the
        standard order) or "random-shuffled" (a seeded order per task);
        otherwise ``model``.
    published: the row of ``lfid.report.published.PUBLISHED`` to set beside it.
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

    def __post_init__(self):
        if (self.scorer is None) == (self.model is None):
            raise LfidError(f"Cell {self.id!r} needs exactly one of scorer (a baseline) or model.")
        if self.scorer not in (None, *BASELINES):
            raise LfidError(f"Cell {self.id!r}: the baseline scorers are "
                            f"{', '.join(BASELINES)}, got {self.scorer!r}.")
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
        if self.seeds and self.scorer == "random":
            raise LfidError(f"Cell {self.id!r}: PHYRE's RandomAgent has no seed; use "
                            f"random-shuffled for seeded random orders.")
        if self.degrade is not None:
            self.degradation  # validates kind, level and seed
            if self.degrade.get("regime") not in REGIMES:
                raise LfidError(f"Cell {self.id!r}: degrade needs a regime, test or train.")
            if self.input != "clip" or self.model != "timesformer" or self.num_frames < 2:
                raise LfidError(f"Cell {self.id!r}: only a TimeSformer on 2 or more simulator "
                                f"frames can be degraded.")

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

    def __post_init__(self):
        for setup in self.setups:
            if setup not in EVAL_SETUPS:
                raise LfidError(f"Experiment {self.name}: unknown setup {setup!r}; use within or "
                                f"cross.")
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


def _setups(values) -> tuple:
    return tuple(SETUP_ALIASES.get(v, v) for v in values)


LADDER_KEYS = ("of", "lfi", "kinds", "regimes", "seeds", "ad_from")


def expand_ladder(ladder: dict, cells: list, source: str) -> list:
    """exp5's cells from its ladder: for every seed, kind, level and regime a
    copy of the GD cell ``of`` with that ``degrade``; for seeds other than
    the cells' own, copies of ``of`` and of the LfI cell ``lfi`` trained with
    that seed (ids suffixed ``-s<seed>``), so each seed has its own 0-error
    point and LfI line.

    ladder: {of, lfi, kinds: {kind: [levels]}, regimes: [test, train],
        seeds: [0, ...], ad_from: the experiment whose AD cells are placed
        on the error axis (default exp3)}.
    """
    if not isinstance(ladder, dict):
        raise LfidError(f"{source}: ladder must be a mapping with of, lfi and kinds.")
    bad = sorted(set(ladder) - set(LADDER_KEYS))
    if bad:
        raise LfidError(f"{source}: ladder has unknown key {bad[0]!r}; the keys are "
                        f"{', '.join(LADDER_KEYS)}.")
    by_id = {c.id: c for c in cells}
    for key in ("of", "lfi"):
        if ladder.get(key) not in by_id:
            raise LfidError(f"{source}: ladder {key} must name a cell of the file, got "
                            f"{ladder.get(key)!r}.")
    base, lfi = by_id[ladder["of"]], by_id[ladder["lfi"]]
    kinds = ladder.get("kinds")
    if not isinstance(kinds, dict) or not kinds:
        raise LfidError(f"{source}: ladder kinds must map a kind to its levels, e.g. "
                        f"perturb: [0.01, 0.05].")
    out = []
    for seed in ladder.get("seeds", [base.seed]):
        suffix = "" if seed == base.seed else f"-s{seed}"
        if suffix:
            out += [replace(cell, id=cell.id + suffix, label=f"{cell.label}, seed {seed}",
                            seed=seed, heatmaps=False) for cell in (lfi, base)]
        # Regime first: the test regime (scoring only) gives the whole curve
        # before the first rung is trained.
        for regime in ladder.get("regimes", list(REGIMES)):
            for kind, levels in kinds.items():
                for level in levels:
                    where = "tested" if regime == "test" else "trained and tested"
                    out.append(replace(
                        base, id=f"{base.id}-{kind}-{level:g}-{regime}{suffix}",
                        label=f"{base.label}, {kind} {level:g}, {where} degraded"
                              + (f", seed {seed}" if suffix else ""),
                        published=None, seed=seed, heatmaps=False,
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


def experiment_from_dict(data: dict, source: str) -> Experiment:
    """An Experiment from a parsed YAML mapping; errors name ``source``."""
    if not isinstance(data, dict):
        raise LfidError(f"{source} must hold a mapping with name, title and cells.")
    known = {f.name for f in fields(Experiment)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise LfidError(f"{source}: unknown key {unknown[0]!r}; the keys are {', '.join(sorted(known))}.")
    missing = [k for k in ("name", "title", "cells") if k not in data]
    if missing:
        raise LfidError(f"{source} lacks the key {missing[0]!r}.")
    cell_keys = {f.name for f in fields(Cell)}
    cells = []
    for item in data["cells"]:
        if not isinstance(item, dict) or "id" not in item or "label" not in item:
            raise LfidError(f"{source}: every cell needs an id and a label.")
        bad = sorted(set(item) - cell_keys)
        if bad:
            raise LfidError(f"{source}: cell {item['id']!r} has unknown key {bad[0]!r}.")
        cells.append(Cell(**item))
    cells = expand_seeds(cells)
    if data.get("ladder") is not None:
        cells += expand_ladder(data["ladder"], cells, source)
    return Experiment(name=str(data["name"]), title=str(data["title"]),
                      question=str(data.get("question", "")),
                      setups=_setups(data.get("setups", ["within"])),
                      folds=tuple(data.get("folds", [0])), cells=tuple(cells),
                      published_rows=tuple(data.get("published_rows", ())),
                      figures=tuple(data.get("figures", ())), ladder=data.get("ladder"))


def experiments_folder() -> Path:
    """configs/experiments of this checkout (lfid is installed editable)."""
    return Path(__file__).resolve().parents[2] / "configs" / "experiments"


def load_experiment(path_or_name: str) -> Experiment:
    """An experiment from a YAML path, or a name in configs/experiments (exp1 ... exp4, demo)."""
    import yaml

    path = Path(path_or_name)
    if not path.exists():
        candidates = sorted(experiments_folder().glob(f"{path_or_name}*.yaml"))
        if len(candidates) != 1:
            names = ", ".join(p.stem for p in sorted(experiments_folder().glob("*.yaml")))
            raise LfidError(f"No experiment file {path_or_name!r}; pass a YAML path or one of: "
                            f"{names}.")
        path = candidates[0]
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise LfidError(f"{path} is not valid YAML ({str(error).splitlines()[0]}).") from None
    return experiment_from_dict(data, str(path))


def _digest(payload) -> str:
    text = json.dumps(payload, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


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


@dataclass(frozen=True)
class Cost:
    """What one stage spends: full simulations (statuses, rollouts), one-step
    first-frame renders, samples written or read, bytes on disk. Upper bounds
    where the statuses are not known yet (a dataset's samples)."""

    simulations: int = 0
    renders: int = 0
    samples: int = 0
    bytes: int = 0


@dataclass
class Context:
    """What every stage of one experiment run uses."""

    scale: Scale
    home: Path          # store/ and experiments/ live here
    cache_dir: Path     # folds and task lists
    status_root: Path   # status caches (one per number of actions)
    pool: Simulator     # a started simulator backend (local or Ray)
    log: Callable = print
    progress: bool = True
    dry_run: bool = False   # plan only: list the stages that would run
    pretrained: dict = field(default_factory=dict)  # model family -> weights source
    compile: bool = False   # torch.compile every trained cell
    stages_run: list = field(default_factory=list)  # what this run computed (not reused)
    costs: dict = field(default_factory=dict)  # (stage, name) -> its planned Cost
    planned: set = field(default_factory=set)  # (sample store, task) a dry run counted
    holdout: str = "test"   # "dev": tune (train on train, test on dev; see HOLDOUTS)

    def __post_init__(self):
        if self.holdout not in HOLDOUTS:
            raise LfidError(f"holdout must be test or dev, got {self.holdout!r}.")

    @property
    def train_split(self) -> str:
        return HOLDOUTS[self.holdout][0]

    @property
    def test_split(self) -> str:
        return HOLDOUTS[self.holdout][1]

    def will(self, stage: str, name: str, cost: Optional["Cost"] = None) -> bool:
        """Record a stage about to run (with what it costs, for a dry run's
        plan); False in a dry run (skip the work)."""
        if self.dry_run and (stage, name) in self.stages_run:
            return False  # planned already (two cells share one dataset)
        self.stages_run.append((stage, name))
        if cost is not None:
            self.costs[(stage, name)] = cost
        if self.dry_run:
            self.log(f"  would {stage}: {name}")
        else:
            self.log(f"  {stage}: {name}")
        return not self.dry_run

    @property
    def store(self) -> Path:
        return self.home / "store"


def _data(ctx: Context, cell: Cell, eval_setup: str, fold: int, split: str,
          tasks: Optional[tuple], degradation=None) -> Path:
    """The dataset a cell trains (split train) or is tested (split test) on,
    its clips degraded where ``degradation`` (exp5) is given."""
    name = ctx.scale.image_data if cell.input == "image" else ctx.scale.clip_data
    testing = split == ctx.test_split
    overrides = {k: v for k, v in cell.data.get(ctx.scale.name, {}).items()
                 if not (testing and k == "num_actions")}  # test actions are the candidates
    config = data_preset(name, eval_setup=eval_setup, fold=fold, split=split, tasks=tasks,
                         **overrides)
    if degradation is not None:  # only this cell reads it: its own frames, no more
        config = replace(config, degradation=degradation.to_json(), frames=cell.num_frames)
    if ctx.scale.num_actions is not None:
        config = replace(config, num_actions=ctx.scale.num_actions)
    if testing:  # a few samples per task, from the candidates the evaluation ranks
        config = replace(config, positives=ctx.scale.test_samples, negatives=ctx.scale.test_samples,
                         num_actions=min(config.num_actions, ctx.scale.candidates), near_solved=0)
    label = split.replace("+", "") + ("" if degradation is None else
                                      f"-{degradation.kind}{degradation.level:g}")
    folder = ctx.store / "data" / f"{SHORT[eval_setup]}{fold}-{label}-{_digest(config.to_json())}"
    if (folder / "manifest.json").exists():
        return folder
    selected = tasks or get_fold(eval_setup, fold).split(split)
    exists = (ctx.status_root / f"actions-{config.num_actions}" / "manifest.json").exists()
    cache = (StatusCache(ctx.status_root, config.num_actions, create=True,
                         phyre_version=ctx.pool.versions()["phyre"])
             if exists or not ctx.dry_run else None)  # a dry run creates nothing
    missing = cache.missing(selected) if cache is not None else list(selected)
    cache_folder = ctx.status_root / f"actions-{config.num_actions}"
    with _stage(ctx, "build the status cache", cache_folder,
                lambda: cache is not None and not cache.missing(selected),
                Cost(simulations=len(missing) * config.num_actions,
                     bytes=len(missing) * (config.num_actions + 128)),
                name=f"{len(missing)} {split} tasks x {config.num_actions} actions "
                     f"({len(missing) * config.num_actions:,} simulations unless a larger cache "
                     f"or phyre's own holds them)") as mine:
        if mine:
            build_status_cache(cache, selected, ctx.pool, progress=ctx.progress, log=ctx.log)
    if ctx.dry_run:
        # Tasks that are in the sample store (or planned already) cost
        # nothing; the rest exactly where the statuses are cached, else at
        # the per-task caps; bytes at the codec's planning ratio.
        store = ctx.store / "samples" / sampling_key(config)
        new = [t for t in selected if (store, t) not in ctx.planned
               and not (task_folder(store, t) / "meta.json").exists()]
        ctx.planned.update((store, t) for t in new)
        near = config.near_solved * len(new)  # at most: invalid draws are dropped
        samples = sum(len(choose_actions(cache.statuses(t), config, t))
                      if cache is not None and cache.has(t)
                      else min(config.positives + config.negatives, config.num_actions)
                      for t in new) + near
        # First frames are renders, but a near-solved draw's label is simulated.
        cost = Cost(simulations=samples if config.frames > 1 else near,
                    renders=samples if config.frames == 1 else 0, samples=samples,
                    bytes=samples * config.frames * config.resolution ** 2 // PLANNING_RATIO)
    else:
        cost = None
    with _stage(ctx, "build data", folder, (folder / "manifest.json").exists, cost) as mine:
        if mine:
            build_dataset(config, folder, cache, ctx.pool, progress=ctx.progress,
                          samples_root=ctx.store / "samples", log=ctx.log)
    return folder


def train_config(ctx: Context, cell: Cell, train_data: Path, test_data: Path,
                 predictor: Optional[Path]) -> TrainConfig:
    """The cell's TrainConfig at this scale: the scale's recipe, then the cell's overrides."""
    model_config = {"preset": ctx.scale.model_preset, **cell.model_config}
    if cell.model == "timesformer":
        model_config.setdefault("num_frames", cell.num_frames)
    # --pretrained FAMILY=SOURCE: an AD cell's classifier is a TimeSformer.
    if cell.model == "ad" and "timesformer" in ctx.pretrained:
        model_config["classifier_pretrained"] = ctx.pretrained["timesformer"]
    elif cell.model in ctx.pretrained:
        model_config["pretrained"] = ctx.pretrained[cell.model]
    if predictor is not None:
        model_config["pretrained"] = str(predictor)
    extra = {"compile": True} if ctx.compile else {}
    return preset_config(ctx.scale.train_preset, train_data=str(train_data),
                         test_data=str(test_data), model=cell.model, model_config=model_config,
                         input=cell.input, num_frames=cell.num_frames, seed=cell.seed,
                         **{**extra, **cell.train.get(ctx.scale.name, {})})


def _run_folder(ctx: Context, cell: Cell, config: TrainConfig, eval_setup: str, fold: int) -> Path:
    frames = f"-nf{cell.num_frames}" if cell.input == "clip" else ""
    return ctx.store / "runs" / (f"{cell.model.replace(':', '-')}{frames}-{SHORT[eval_setup]}"
                                 f"{fold}-{_digest(asdict(config))}")


def _trained(folder: Path) -> bool:
    summary = read_json(folder / "summary.json")
    return summary is not None and not summary["interrupted"]


@contextmanager
def _stage(ctx: Context, stage: str, output: Path, done: Callable[[], bool],
           cost: Optional[Cost] = None, name: Optional[str] = None):
    """Claim one stage's output (``lfid.locks``) for the ``with`` block:
    yields True where this driver runs the stage now, False where it is
    done (found so, or finished by another driver that this one waited
    for) or where a dry run only lists it."""
    name = name or output.name
    if done():
        yield False
    elif ctx.dry_run:
        ctx.will(stage, name, cost)
        yield False
    else:
        with claim(output, f"{stage} {name}", done, ctx.log) as mine:
            yield mine and ctx.will(stage, name, cost)


def _run(ctx: Context, cell: Cell, config: TrainConfig, eval_setup: str, fold: int) -> Path:
    folder = _run_folder(ctx, cell, config, eval_setup, fold)
    with _stage(ctx, "train", folder, lambda: _trained(folder)) as mine:
        if mine and train(config, folder, progress=ctx.progress, log=ctx.log)["interrupted"]:
            raise KeyboardInterrupt  # the checkpoint is saved; a rerun resumes it
    return folder


def _evaluate(ctx: Context, cell: Cell, scorer, eval_setup: str, fold: int,
              tasks: Optional[tuple]) -> dict:
    config = EvalConfig(eval_setup=eval_setup, fold=fold, split=ctx.test_split,
                        candidates=ctx.scale.candidates, tasks=tasks)
    # Named by what is scored, not by the cell, so experiments share evaluations.
    kind = scorer.name.split(":")[0]
    folder = ctx.store / "eval" / f"{kind}-{SHORT[eval_setup]}{fold}-{config.fingerprint(scorer)}"
    done = lambda: (folder / RESULTS_NAME).exists()  # noqa: E731
    cost = _evaluation_cost(ctx, scorer.needs, eval_setup, fold, tasks) if ctx.dry_run else None
    with _stage(ctx, "evaluate", folder, done, cost) as mine:
        if mine:
            evaluate(scorer, config, ctx.pool, folder, progress=ctx.progress,
                     log=ctx.log)
    results = read_json(folder / RESULTS_NAME)
    if results is None:  # a dry run
        return {"folder": str(folder)}
    return {"folder": str(folder), **{k: results[k] for k in (
        "auccess", "num_tasks", "solved", "candidates", "simulations_per_task", "seconds",
        "per_template")}}


def _evaluation_cost(ctx: Context, needs: str, eval_setup: str, fold: int,
                     tasks: Optional[tuple]) -> Cost:
    """At most 100 simulated attempts per task, plus what scoring needs: a
    first-frame render or a full rollout of every candidate."""
    count = len(tasks or get_fold(eval_setup, fold).split(ctx.test_split))
    scored = count * ctx.scale.candidates
    if needs == NEEDS_ROLLOUTS:
        # A rollout per candidate, counted as a full simulation (an upper
        # bound: scoring truncates them to the frames read), and the
        # attempts whose status the truncated rollouts did not tell.
        return Cost(simulations=scored + count * MAX_ATTEMPTS)
    return Cost(simulations=count * MAX_ATTEMPTS, renders=scored if needs == NEEDS_FIRST_FRAMES
                else 0)


def _heatmaps(ctx: Context, scorer, test_tasks: tuple, eval_setup: str) -> Optional[str]:
    """Heat maps of a run's ModelScorer, drawn once into its run folder."""
    from lfid.report.heatmap import task_map, write_heatmaps

    out = scorer.run / "heatmaps.png"
    if scorer.needs != NEEDS_FIRST_FRAMES and not out.exists():
        return None
    # One test task from each of four templates spread over the 25.
    by_template = group_by_template(test_tasks)
    picks = [ids[0] for ids in list(by_template.values())[::max(1, len(by_template) // 4)]][:4]
    with _stage(ctx, "draw heat maps", out, out.exists, name=", ".join(picks)) as mine:
        if mine:
            write_heatmaps([task_map(t, ctx.pool, scorer) for t in picks], out,
                           title=f"{SHORT[eval_setup]} test tasks: solving actions (left) beside "
                                 f"the model's P(success) (right)")
    return str(out)


def cell_data(ctx: Context, cell: Cell, eval_setup: str, fold: int, train_tasks: Optional[tuple],
              test_tasks: Optional[tuple]) -> tuple:
    """(train data, test data) of a model cell. An exp5 cell of regime
    "train" trains and is tested on degraded clips; of regime "test" it has
    the undegraded cell's data (so the same run: it is only scored on
    degraded clips)."""
    degradation = cell.degradation if cell.degrade and cell.degrade["regime"] == "train" else None
    return (_data(ctx, cell, eval_setup, fold, ctx.train_split, train_tasks, degradation),
            _data(ctx, cell, eval_setup, fold, ctx.test_split, test_tasks, degradation))


def _dynamics_error(ctx: Context, cell: Cell, eval_setup: str, fold: int,
                    test_tasks: Optional[tuple]) -> Optional[dict]:
    """exp5's error axis: the cell's degraded test clips against the true
    ones, the same samples (``lfid.degrade.dynamics_error``), kept in the
    degraded test dataset's folder."""
    from lfid.data.dataset import PhyreSamples
    from lfid.degrade import dynamics_error

    truth = _data(ctx, cell, eval_setup, fold, ctx.test_split, test_tasks)
    degraded = _data(ctx, cell, eval_setup, fold, ctx.test_split, test_tasks, cell.degradation)
    if ctx.dry_run:
        return None
    path = degraded / "dynamics_error.json"
    stored = read_json(path)
    if stored is None:
        a, b = (PhyreSamples(folder, mode="clip", num_frames=cell.num_frames)
                for folder in (truth, degraded))
        if a.manifest["counts"] != b.manifest["counts"]:
            raise LfidError(f"{degraded} does not hold the samples of {truth}; delete it and "
                            f"run again.")
        every = np.arange(len(a))
        stored = dynamics_error(a.colour_frames(every), b.colour_frames(every), cell.num_frames)
        write_json_atomic(path, stored, indent=1)
    return stored


def run_cell(ctx: Context, cell: Cell, eval_setup: str, fold: int, train_tasks: Optional[tuple],
             test_tasks: Optional[tuple], done: dict) -> dict:
    """Run (or find done) one cell on one setup and fold; returns its record.

    train_tasks, test_tasks: the scale's subsets of the fold (None = a whole split).
    done: the records of this setup and fold's earlier cells, by cell id.
    """
    record = {"cell": cell.id, "label": cell.label, "eval_setup": eval_setup, "fold": fold}
    if cell.scorer is not None:
        scorer = RandomScorer() if cell.scorer == "random" else ShuffledRandomScorer(seed=cell.seed)
        record["eval"] = _evaluate(ctx, cell, scorer, eval_setup, fold, test_tasks)
        return record
    train_data, test_data = cell_data(ctx, cell, eval_setup, fold, train_tasks, test_tasks)
    if cell.degrade is not None:
        record.update(degrade=cell.degrade, dynamics_error=_dynamics_error(
            ctx, cell, eval_setup, fold, test_tasks))
    predictor = Path(done[cell.predictor_from]["run"]) if cell.predictor_from else None
    config = train_config(ctx, cell, train_data, test_data, predictor)
    run = _run(ctx, cell, config, eval_setup, fold)
    record.update(run=str(run), train_data=str(train_data))
    if ctx.dry_run and not (run / "summary.json").exists():
        if cell.evaluate:  # what its scorer will need, from the cell alone
            needs = NEEDS_ROLLOUTS if cell.input == "clip" and cell.model != "ad" \
                and cell.num_frames > 1 else NEEDS_FIRST_FRAMES  # as ModelScorer decides
            ctx.will("evaluate", f"{run.name} once trained",
                     _evaluation_cost(ctx, needs, eval_setup, fold, test_tasks))
        return record
    summary = read_json(run / "summary.json")
    manifest = read_json(train_data / "manifest.json")
    record.update(train_seconds=summary["seconds"], test=summary["test"],
                  resolution=manifest["config"]["resolution"], train_tasks=len(manifest["tasks"]))
    if cell.evaluate:
        from lfid.scoring import DegradedClipScorer, ModelScorer

        scorer = ModelScorer(run) if cell.degrade is None else \
            DegradedClipScorer(run, cell.degradation)
        record["eval"] = _evaluate(ctx, cell, scorer, eval_setup, fold, test_tasks)
        if cell.heatmaps:
            record["heatmaps"] = _heatmaps(ctx, scorer, test_tasks or get_fold(
                eval_setup, fold).split(ctx.test_split), eval_setup)
    return record


def fold_tasks(ctx: Context, eval_setup: str, fold: int) -> tuple:
    """(train + dev tasks, test tasks) of a setup and fold at the context's
    scale (each None where the scale takes the whole split)."""
    split = get_fold(eval_setup, fold)
    scale = ctx.scale
    return (spread_over_templates(split.split(ctx.train_split), scale.train_tasks, scale.templates),
            spread_over_templates(split.split(ctx.test_split), scale.test_tasks, scale.templates))


def train_on_ray(ctx: Context, experiment: Experiment, setups: tuple, folds: tuple,
                 gpus_per_cell: Optional[int] = None) -> list:
    """Train every missing cell of the experiment as a Ray task, side by side
    as the cluster's resources allow, before the cells are evaluated.

    The data stages run here, through ``ctx.pool`` (a RaySimulatorPool spreads
    their simulations over the cluster). Cells that start from another cell's
    run (serial AD) are submitted once that run exists. A cell asks Ray for
    ``gpus_per_cell`` GPUs (default: 1 at the paper scale, none at cpu) and
    one CPU (or one per GPU); with several GPUs it trains with DDP through
    torchrun on its node. The store must be a folder every node sees (a
    shared file system). Returns the run folders trained.
    """
    from lfid.sim.ray_pool import require_ray
    from lfid.train_job import train_job

    ray = require_ray()
    gpus = (1 if ctx.scale.model_preset == "paper" else 0) if gpus_per_cell is None \
        else gpus_per_cell
    job = ray.remote(train_job).options(num_gpus=gpus, num_cpus=max(1, gpus), max_retries=0)
    planned: dict = {}
    trained = []
    waves = ([c for c in experiment.cells if c.model and not c.predictor_from],
             [c for c in experiment.cells if c.model and c.predictor_from])
    for wave in waves:
        futures = []
        for eval_setup in setups:
            for fold in folds:
                train_tasks, test_tasks = fold_tasks(ctx, eval_setup, fold)
                for cell in wave:
                    train_data, test_data = cell_data(ctx, cell, eval_setup, fold, train_tasks,
                                                      test_tasks)
                    predictor = planned.get((cell.predictor_from, eval_setup, fold))
                    config = train_config(ctx, cell, train_data, test_data, predictor)
                    folder = _run_folder(ctx, cell, config, eval_setup, fold)
                    planned[(cell.id, eval_setup, fold)] = folder
                    if folder in trained:
                        continue  # another cell's run (exp5's test regime): submitted once
                    if not _trained(folder) and ctx.will("train on Ray", folder.name):
                        futures.append(job.remote(asdict(config), str(folder), max(1, gpus)))
                        trained.append(folder)
        if futures:
            ctx.pool.release()  # the simulator actors' CPUs go to the training tasks
        for summary in ray.get(futures):
            if summary["interrupted"]:
                raise KeyboardInterrupt  # a checkpoint is saved; a rerun resumes it
    return trained


def measure_rates(pool, pairs: int = 256) -> tuple:
    """(status simulations/s, first-frame renders/s) per simulator process of
    this pool, timed on standard actions of one task after a warm-up."""
    from lfid.tasks import standard_actions

    task = ["00000:000"] * pairs
    actions = standard_actions(pairs)
    pool.statuses(task[:8], actions[:8])  # loads the task in every worker
    rates = []
    for run in (lambda: pool.statuses(task, actions), lambda: pool.first_frames(task, actions)):
        started = time.perf_counter()
        run()
        rates.append(pairs / (time.perf_counter() - started) / pool.num_workers)
    return tuple(rates)


def plan_lines(costs: dict, rates: tuple) -> list:
    """A dry run's plan: per stage and in total, simulations, renders,
    samples, MiB on disk and CPU-hours at the measured per-core rates."""
    simulate_rate, render_rate = rates
    by_stage: dict = {}
    for (stage, _), cost in costs.items():
        total = by_stage.setdefault(stage, [0, 0, 0, 0])
        for i, value in enumerate((cost.simulations, cost.renders, cost.samples, cost.bytes)):
            total[i] += value
    lines = [f"plan: on this machine's measured rates per core, {simulate_rate:.0f} "
             f"simulations/s and {render_rate:.0f} first-frame renders/s; samples are upper bounds "
             f"where the statuses are not cached yet; training is not included (GPU work)",
             f"  {'stage':24} {'simulations':>14} {'renders':>14} {'samples':>12} {'MiB':>9} "
             f"{'CPU-hours':>10}"]
    order = ("build the status cache", "build data", "evaluate")
    by_stage = dict(sorted(by_stage.items(),
                           key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
    by_stage["total"] = [sum(values) for values in zip(*by_stage.values())]
    for stage, (sims, renders, samples, size) in by_stage.items():
        hours = (sims / simulate_rate + renders / render_rate) / 3600
        lines.append(f"  {stage:24} {sims:>14,} {renders:>14,} {samples:>12,} "
                     f"{size / 2 ** 20:>9.1f} {hours:>10.2f}")
    return lines


def folds_to_run(experiment: Experiment, scale: Scale, folds: Optional[tuple] = None) -> tuple:
    """The folds named on the command line, else the scale's (paper: 0-9),
    else the experiment file's (the CPU default)."""
    return tuple(folds) if folds else (scale.folds or experiment.folds)


def experiment_folder(home: Path, experiment: Experiment, scale: Scale,
                      holdout: str = "test") -> Path:
    """Where an experiment's record and report live; a tuning run (holdout
    dev) has its own folder beside the real one."""
    suffix = "" if holdout == "test" else f"-{holdout}"
    return home / "experiments" / f"{experiment.name}-{scale.name}{suffix}"


def run_experiment(experiment: Experiment, scale: Scale, home: Path, cache_dir: Path, pool,
                   setups: Optional[tuple] = None, folds: Optional[tuple] = None,
                   log: Callable = print, progress: bool = True, dry_run: bool = False,
                   status_root: Optional[Path] = None, pretrained: Optional[dict] = None,
                   compile: bool = False, ray: bool = False,
                   gpus_per_cell: Optional[int] = None, holdout: str = "test") -> tuple:
    """Run every missing cell; returns (the experiment's folder, stages run).

    The record is rewritten after each finished cell, so an interruption
    loses at most the cell in progress, and that one resumes from its stages.
    folds: default the scale's (paper: all ten), else the experiment file's.
    dry_run: list the stages that would run, run none and write nothing.
    status_root: where status caches live (default cache_dir/status).
    pretrained: model family (vit, swin, beit, timesformer, ...) -> weights
        source (hub or a local file or folder) for every cell of that family.
    compile: torch.compile every trained cell.
    ray: train the cells as Ray tasks side by side (``train_on_ray``) before
        they are evaluated; give ``pool`` a RaySimulatorPool so that the
        simulation stages use the cluster too. The store, records and reports
        are the same as a local run's.
    holdout: "dev" tunes a recipe: cells train on the fold's train split and
        are tested on its dev split (the test split is not touched), and the
        record goes to ``<name>-<scale>-dev``.
    """
    setups = _setups(setups) if setups else experiment.setups
    folds = folds_to_run(experiment, scale, folds)
    experiment = replace(experiment, setups=setups, folds=folds)  # validates them
    folder = experiment_folder(home, experiment, scale, holdout)
    path = folder / RECORD
    stored = read_json(path) or {}
    records = {(r["cell"], r["eval_setup"], r["fold"]): r for r in stored.get("records", [])}
    ctx = Context(scale=scale, home=Path(home), cache_dir=Path(cache_dir),
                  status_root=Path(status_root or Path(cache_dir) / "status"), pool=pool, log=log,
                  progress=progress, dry_run=dry_run, pretrained=dict(pretrained or {}),
                  compile=compile, holdout=holdout)
    started = time.perf_counter()
    if ray and not dry_run:
        train_on_ray(ctx, experiment, setups, folds, gpus_per_cell)
    total = len(setups) * len(folds) * len(experiment.cells)
    count = 0
    for eval_setup in setups:
        for fold in folds:
            train_tasks, test_tasks = fold_tasks(ctx, eval_setup, fold)
            done = {}
            for cell in experiment.cells:
                count += 1
                log(f"[{count}/{total}] {experiment.name} {cell.id}: {SHORT[eval_setup]} fold {fold}")
                record = run_cell(ctx, cell, eval_setup, fold, train_tasks, test_tasks, done)
                done[cell.id] = record
                if not dry_run:
                    records[(cell.id, eval_setup, fold)] = record
                    _write_record(path, experiment, scale, records, home, holdout, log)
    if dry_run and ctx.costs:
        for line in plan_lines(ctx.costs, measure_rates(pool)):
            log(line)
    verb = "would run" if dry_run else "run"
    log(f"{experiment.name}: {len(ctx.stages_run)} stages {verb}, the rest reused, "
        f"{time.perf_counter() - started:.0f} s")
    return folder, ctx.stages_run


def _write_record(path: Path, experiment: Experiment, scale: Scale, records: dict, home: Path,
                  holdout: str, log: Callable) -> None:
    """Rewrite the experiment's record with ``records`` merged into what is
    stored, under the record's lock: another driver of the same experiment
    may have written cells since this one read it."""
    with claim(path, f"the record {path.parent.name}", lambda: False, log):
        stored = read_json(path) or {}
        merged = {(r["cell"], r["eval_setup"], r["fold"]): r for r in stored.get("records", [])}
        merged.update(records)
        records.update(merged)
        write_json_atomic(path, _record(experiment, scale, merged, home, holdout), indent=1)


def _record(experiment: Experiment, scale: Scale, records: dict, home: Path,
            holdout: str = "test") -> dict:
    record = {"experiment": json.loads(json.dumps(asdict(experiment), default=list)),
              "scale": asdict(scale), "records": list(records.values()),
              "tested_on": HOLDOUTS[holdout][1], "code_version": code_version()}
    if experiment.ladder is not None:
        record["placed"] = placed_ad_models(home, experiment.ladder.get("ad_from", "exp3"), scale)
    return record


def placed_ad_models(home: Path, name: str, scale: Scale) -> list:
    """exp5: the AD cells of experiment ``name`` (exp3) at this scale, to be
    placed on the dynamics-error axis by their measured test dynamics loss
    (the same pixel MSE on the same test samples); [] until it has run."""
    stored = read_json(Path(home) / "experiments" / f"{name}-{scale.name}" / RECORD) or {}
    models = {c["id"] for c in stored.get("experiment", {}).get("cells", [])
              if c.get("model") == "ad"}
    return [{"experiment": name, "cell": r["cell"], "label": r["label"],
             "eval_setup": r["eval_setup"], "fold": r["fold"], "auccess": r["eval"]["auccess"],
             "pixel_mse": r["test"]["dynamics"]}
            for r in stored.get("records", [])
            if r["cell"] in models and "eval" in r and "auccess" in r["eval"]
            and (r.get("test") or {}).get("dynamics") is not None]
