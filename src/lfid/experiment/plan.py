"""An experiment as a graph of stages: a pure function of its inputs.

``plan_experiment(experiment, scale, setups, folds, ...)`` reads nothing
but the shipped fold lists and writes nothing. For every eval setup, fold
and cell it names the stages that make the cell's record:

    status cache -> data (train; test) -> train -> evaluate [-> heat maps]
                                            ^ serial AD: the predictor's run
    exp5's degraded cells: data of degraded clips, and their dynamics error

Each stage's output is named by a hash of the config that makes it (store
folders ``<home>/store/{data,runs,eval}/NAME-HASH``), so a stage that two
cells or two experiments share is one stage, and a changed config gets a new
folder. An evaluation's folder is named by its scorer's fingerprint, which
for a trained model depends on what building it resolves (TimeSformer's
sequence length, for one); the stage names its run and config, and the
folder is resolved when the run exists. Each stage is an object of its
kind's class (``lfid.experiment.stages``), with the resources it asks for.

Executors (``lfid.experiment.executors``) run the same plan: locally, as a
dry run that prints the plan and its costs, on Ray, or on Slurm.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

from lfid.data.build import DataConfig, preset as data_preset
from lfid.data.cache import cache_folder
from lfid.errors import LfidError
from lfid.evaluate import EvalConfig
from lfid.experiment.spec import (HOLDOUTS, SHORT, Cell, Experiment, Scale, candidates_of,
                                  fold_tasks, folds_to_run, setup_names, with_families)
from lfid.experiment.stages import (DATA, DYNAMICS_ERROR, EVALUATE, HEATMAPS,  # noqa: F401
                                    STATUS_CACHE, TRAIN, DataStage, DynamicsErrorStage,
                                    EvaluateStage, HeatmapsStage, Stage, StatusCacheStage,
                                    TrainStage, store_of)
from lfid.scorers import scorer_entry
from lfid.tasks import BALL, get_fold, tier_of_setup
from lfid.recipes import preset_config
from lfid.train_config import AD_CLASSIFIER, VIDEO_CLASSIFIERS, TrainConfig


@dataclass(frozen=True)
class CellPlan:
    """The stages whose outputs make one cell's record on one setup and fold."""

    cell: Cell
    eval_setup: str
    fold: int
    train_data: Optional[str] = None
    test_data: Optional[str] = None
    train: Optional[str] = None
    evaluate: Optional[str] = None
    heatmaps: Optional[str] = None
    dynamics_error: Optional[str] = None


@dataclass(frozen=True)
class Plan:
    """stages: name -> Stage, each after the stages it needs; cells: the
    table's rows in order (setup, fold, cell)."""

    experiment: Experiment
    scale: Scale
    holdout: str
    stages: dict
    cells: tuple

    def needed_by(self, name: str) -> list:
        """The stages ``name`` needs, transitively, then itself, in order."""
        order, seen = [], set()

        def visit(key):
            if key in seen:
                return
            seen.add(key)
            for need in self.stages[key].needs:
                visit(need)
            order.append(self.stages[key])

        visit(name)
        return order

    def of_cell(self, cell: CellPlan) -> list:
        """Every stage a cell's record needs, in order, each once."""
        names = [n for n in (cell.train_data, cell.test_data, cell.train, cell.evaluate,
                             cell.heatmaps, cell.dynamics_error) if n]
        out, seen = [], set()
        for name in names:
            for stage in self.needed_by(name):
                if stage.name not in seen:
                    seen.add(stage.name)
                    out.append(stage)
        return out


def digest(payload) -> str:
    text = json.dumps(payload, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def data_config(scale: Scale, cell: Cell, eval_setup: str, fold: int, split: str,
                tasks: Optional[tuple], testing: bool, degradation=None) -> DataConfig:
    """The dataset a cell trains on (``testing`` False) or is tested on, its
    clips degraded where ``degradation`` (exp5) is given."""
    name = {"image": scale.image_data, "clip": scale.clip_data,
            "scene": scale.scene_data}[cell.input]
    overrides = {k: v for k, v in cell.data.get(scale.name, {}).items()
                 if not (testing and k == "num_actions")}  # test actions are the candidates
    config = data_preset(name, eval_setup=eval_setup, fold=fold, split=split, tasks=tasks,
                         **overrides)
    if degradation is not None:  # only this cell reads it: its own frames, no more
        config = replace(config, degradation=degradation.to_json(), frames=cell.num_frames)
    if scale.num_actions is not None:
        config = replace(config, num_actions=scale.num_actions)
    if testing:  # a few samples per task, from the candidates the evaluation ranks
        config = replace(config, positives=scale.test_samples, negatives=scale.test_samples,
                         num_actions=min(config.num_actions, scale.candidates), near_solved=0)
    return config


def data_folder(store: Path, config: DataConfig, degradation=None) -> Path:
    """A dataset's folder in the store (``store/data/``): the setup, fold and
    split, exp5's degradation, a digest of its config. The experiments and
    ``lfid data build`` name datasets so, and find each other's."""
    label = config.split.replace("+", "") + ("" if degradation is None else
                                             f"-{degradation.kind}{degradation.level:g}")
    return (Path(store) / "data"
            / f"{SHORT[config.eval_setup]}{config.fold}-{label}-{digest(config.to_json())}")


def train_config(scale: Scale, cell: Cell, train_data: Path, test_data: Optional[Path],
                 predictor: Optional[Path], pretrained: Optional[dict] = None,
                 compile: bool = False) -> TrainConfig:
    """The cell's TrainConfig at this scale: the scale's recipe, then the cell's overrides.

    test_data: the samples whose losses it measures when trained (Table 3), or None.

    pretrained: model family -> weights source for every cell of that family;
    an AD cell's classifier takes its family's (timesformer's, unless the
    cell names another classifier). predictor: serial AD's run.
    """
    pretrained = pretrained or {}
    model_config = {"preset": scale.model_preset, **cell.model_config}
    if cell.model in VIDEO_CLASSIFIERS:
        model_config.setdefault("num_frames", cell.num_frames)
    classifier = model_config.get("classifier", AD_CLASSIFIER)
    if cell.model == "ad" and classifier in pretrained:
        model_config["classifier_pretrained"] = pretrained[classifier]
    elif cell.model in pretrained:
        model_config["pretrained"] = pretrained[cell.model]
    if predictor is not None:
        model_config["pretrained"] = str(predictor)
    extra = {"compile": True} if compile else {}
    config = preset_config(scale.train_preset, train_data=str(train_data),
                           test_data=None if test_data is None else str(test_data),
                           model=cell.model, model_config=model_config,
                           input=cell.input, num_frames=cell.num_frames, seed=cell.seed,
                           **{**extra, **cell.train.get(scale.name, {})})
    # The family's schema refuses a bad option here, before any stage runs,
    # not in a training job after the stages before it.
    from lfid.models import check_model_config

    check_model_config(cell.model, config.model_config, f"cell {cell.id}'s model config")
    return config


def run_folder(store: Path, config: TrainConfig, eval_setup: str, fold: int) -> Path:
    """A run's folder in the store (``store/runs/``): the family, the clip
    length, the setup and fold it trains on, a digest of its config. The
    experiments and ``lfid train`` name runs so, and find each other's."""
    frames = f"-nf{config.num_frames}" if config.input == "clip" else ""
    return (Path(store) / "runs" / f"{config.model.replace(':', '-')}{frames}-"
            f"{SHORT[eval_setup]}{fold}-{digest(config.identity())}")


class _Builder:
    """Collects stages, one per name."""

    def __init__(self, store: Path, status_root: Path):
        self.store, self.status_root = store, status_root
        self.stages: dict = {}

    def add(self, stage: Stage) -> str:
        self.stages.setdefault(stage.name, stage)
        return stage.name

    def status_cache(self, config: DataConfig, selected: tuple) -> str:
        """The stage that caches the statuses of ``selected`` (config's
        eval setup and num_actions); its name."""
        # Each tier has its own action list, so its own caches (lfid.data.cache).
        cache = cache_folder(self.status_root, config.num_actions,
                             tier_of_setup(config.eval_setup))
        name = (f"{len(selected)} {config.split} tasks x {config.num_actions} actions "
                f"(task list {digest(list(selected))})")
        return self.add(StatusCacheStage(name, cache, config=config, tasks=selected,
                              options={"status_root": self.status_root}))

    def data(self, config: DataConfig, selected: tuple, degradation=None) -> str:
        """The status cache and dataset stages of one dataset; its name."""
        cache_stage = self.status_cache(config, selected)
        folder = data_folder(self.store, config, degradation)
        return self.add(DataStage(folder.name, folder, (cache_stage,), config, selected,
                              {"status_root": self.status_root}))


def chosen_cells(experiment: Experiment, ids: Optional[tuple]) -> Optional[set]:
    """The ids of the cells that ``ids`` name (a seeded cell's id names all
    its seeds), with the predictor cells they train from; None: all."""
    if ids is None:
        return None
    groups = {cell.group or cell.id for cell in experiment.cells}
    unknown = [i for i in ids if i not in groups and all(c.id != i for c in experiment.cells)]
    if unknown:
        raise LfidError(f"{experiment.name} has no cell {unknown[0]!r:.40}; its cells are "
                        f"{', '.join(sorted(groups))}.")
    chosen = {cell.id for cell in experiment.cells if cell.id in ids or cell.group in ids}
    for cell in reversed(experiment.cells):  # a predictor is an earlier cell
        if cell.id in chosen and cell.predictor_from is not None:
            chosen.add(cell.predictor_from)
    return chosen


def plan_experiment(experiment: Experiment, scale: Scale, home: Path, status_root: Path,
                    setups: Optional[tuple] = None, folds: Optional[tuple] = None,
                    holdout: str = "test", pretrained: Optional[dict] = None,
                    compile: bool = False, cells: Optional[tuple] = None) -> Plan:
    """The experiment's stages at this scale on these setups and folds
    (default: the file's setups; the scale's folds, else the file's), of
    the cells named (``chosen_cells``; default every cell)."""
    if experiment.scales and scale.name not in experiment.scales:
        raise LfidError(f"{experiment.name} is written for the {' and '.join(experiment.scales)} "
                        f"scale (its cells set options of that scale's models); run it with "
                        f"--scale {experiment.scales[0]}.")
    setups = setup_names(setups) if setups else experiment.setups
    folds = folds_to_run(experiment, scale, folds)
    experiment = replace(experiment, setups=setups, folds=folds)  # validates them
    experiment = with_families(experiment, scale)
    chosen = chosen_cells(experiment, cells)
    train_split, test_split = HOLDOUTS[holdout]
    build = _Builder(store_of(home), Path(status_root))
    planned = []
    for eval_setup in setups:
        for fold in folds:
            train_tasks, test_tasks = fold_tasks(scale, eval_setup, fold, holdout)
            split = get_fold(eval_setup, fold)
            chosen_train = train_tasks or split.split(train_split)
            chosen_test = test_tasks or split.split(test_split)
            shared_evaluation = EvalConfig(eval_setup=eval_setup, fold=fold, split=test_split,
                                           candidates=scale.candidates, tasks=test_tasks)
            runs: dict = {}
            for cell in experiment.cells:
                if chosen is not None and cell.id not in chosen:
                    continue
                if not cell.runs_on(eval_setup):  # an online agent where PHYRE ran one
                    continue
                online = cell.online_value(eval_setup)
                # A cell may rank another number of candidates (PHYRE's agents' protocol).
                ranked = candidates_of(cell, scale, eval_setup)
                evaluation = replace(shared_evaluation, candidates=ranked)
                if cell.scorer is not None:  # a registered scorer (lfid.scorers)
                    options, needs = {"scorer": cell.scorer, "seed": cell.seed}, ()
                    if online is not None:  # MEM-O's test-simulation weight, or a plugin's
                        options["online"] = online
                    label = f"{cell.scorer}{' online' if online is not None else ''}"
                    if scorer_entry(cell.scorer).learns_from_statuses:  # MEM: the training
                        learned = DataConfig(eval_setup=eval_setup, fold=fold,  # statuses
                                             split=train_split, tasks=train_tasks,
                                             num_actions=ranked)
                        needs = (build.status_cache(learned, chosen_train),)
                        options.update(status_root=build.status_root, train_tasks=chosen_train)
                    else:
                        label += f" seed {cell.seed}"
                    name = build.add(EvaluateStage(f"{label} on {SHORT[eval_setup]}{fold} "
                                           f"{test_split}", None, needs, evaluation,
                                           chosen_test, options))
                    planned.append(CellPlan(cell, eval_setup, fold, evaluate=name))
                    continue
                # exp5: regime "train" trains and tests on degraded clips; regime
                # "test" has the undegraded cell's data (so the same run).
                degradation = cell.degradation
                trained_on = degradation if cell.degrade and cell.degrade["regime"] == "train" \
                    else None
                train_config_ = data_config(scale, cell, eval_setup, fold, train_split,
                                            train_tasks, False, trained_on)
                train_data = build.data(train_config_, chosen_train, trained_on)
                needs, test_data, test_folder = [train_data], None, None
                if experiment.test_losses:  # Table 3's samples, with their status cache
                    test_data = build.data(data_config(scale, cell, eval_setup, fold, test_split,
                                                       test_tasks, True, trained_on),
                                           chosen_test, trained_on)
                    needs.append(test_data)
                    test_folder = build.stages[test_data].output
                predictor = None
                if cell.predictor_from:
                    predictor_stage = runs[cell.predictor_from]
                    predictor = build.stages[predictor_stage].output
                    needs.append(predictor_stage)
                config = train_config(scale, cell, build.stages[train_data].output,
                                      test_folder, predictor, pretrained, compile)
                run = run_folder(build.store, config, eval_setup, fold)
                train = build.add(TrainStage(run.name, run, tuple(needs), config,
                                             resources=scale.train_resources))
                runs[cell.id] = train
                error = None
                if cell.degrade is not None:  # the error axis: degraded test clips vs true
                    truth = build.data(data_config(scale, cell, eval_setup, fold, test_split,
                                                   test_tasks, True), chosen_test)
                    degraded = build.data(data_config(scale, cell, eval_setup, fold, test_split,
                                                      test_tasks, True, degradation),
                                          chosen_test, degradation)
                    error = build.add(DynamicsErrorStage(
                        f"dynamics error of {degraded}",
                        build.stages[degraded].output / "dynamics_error.json",
                        (truth, degraded), options={"truth": build.stages[truth].output,
                                                    "num_frames": cell.num_frames}))
                evaluate = heatmaps = None
                if cell.evaluate:
                    scorer = ({"scorer": "model"} if cell.degrade is None else
                              {"scorer": "degraded", "degrade": cell.degrade})
                    scorer["train_config"] = config  # what it will need, before it is trained
                    if online is not None:  # DQN-O: its fine-tune iterations
                        scorer["online"] = online
                    evaluate = build.add(EvaluateStage(
                        f"{run.name}{_degraded_label(cell)}"
                                  f"{' online' if online else ''} on "
                                  f"{SHORT[eval_setup]}{fold} {test_split}",
                        run, (train,), evaluation, chosen_test, scorer))
                    # PHYRE-2B has no heat map (lfid.report.heatmap): two balls an action.
                    if cell.heatmaps and _draws_heatmaps(config) and \
                            tier_of_setup(eval_setup) == BALL:
                        heatmaps = build.add(HeatmapsStage(f"heat maps of {run.name}",
                                                   run / "heatmaps.png", (train,),
                                                   tasks=_heatmap_tasks(chosen_test),
                                                   options={"eval_setup": eval_setup,
                                                            "num_actions": scale.heatmap_actions}))
                planned.append(CellPlan(cell, eval_setup, fold, train_data, test_data, train,
                                      evaluate, heatmaps, error))
    return Plan(experiment, scale, holdout, build.stages, tuple(planned))


def _draws_heatmaps(config: TrainConfig) -> bool:
    """Heat maps need a scorer of single actions without rollouts: of first
    frames or of scenes (``evaluate.model_needs``, ``evaluate.MAPPABLE_NEEDS``)."""
    from lfid.evaluate import MAPPABLE_NEEDS, model_needs
    from lfid.models.registry import scoring_input  # here: the registry imports torch

    return model_needs(scoring_input(config.model, config.input),
                       config.num_frames) in MAPPABLE_NEEDS


def _degraded_label(cell: Cell) -> str:
    if cell.degrade is None:
        return ""
    return f" {cell.degrade['kind']} {cell.degrade['level']:g} seed {cell.degrade.get('seed', 0)}"


def _heatmap_tasks(test_tasks: tuple) -> tuple:
    """One test task from each of four templates spread over the 25."""
    from lfid.tasks import group_by_template

    by_template = group_by_template(test_tasks)
    return tuple(ids[0] for ids in list(by_template.values())[::max(1, len(by_template) // 4)])[:4]
