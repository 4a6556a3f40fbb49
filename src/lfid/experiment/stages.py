"""What each kind of stage does, and when it is done: one function each.

The executors (``lfid.experiment.executors``) decide when a stage runs and
who runs it (claiming its output with a lock, ``lfid.locks``); the functions
here only do the work, through the stage's own module (status cache,
datasets, training, evaluation, heat maps, exp5's dynamics error).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from lfid.errors import LfidError
from lfid.evaluate import RESULTS_NAME
from lfid.experiment.plan import (DATA, DYNAMICS_ERROR, EVALUATE, HEATMAPS, STATUS_CACHE,
                                  TRAIN, Stage)
from lfid.experiment.spec import SHORT
from lfid.files import read_json, write_json_atomic
from lfid.sim.simulator import Simulator

# What a record keeps of an evaluation's results.json.
EVAL_FIELDS = ("auccess", "num_tasks", "solved", "candidates", "simulations_per_task", "seconds",
               "per_template")


@dataclass
class Workspace:
    """What stages run with: the simulator, the store, where lines go."""

    pool: Simulator
    store: Path
    log: Callable[[str], None] = print
    progress: bool = True


def trained(run: Path) -> bool:
    summary = read_json(Path(run) / "summary.json")
    return summary is not None and not summary["interrupted"]


def status_cache(stage: Stage, create: bool = False, pool: Optional[Simulator] = None):
    """The StatusCache a status-cache or data stage reads (None where it does
    not exist and ``create`` is False): of its tasks' tier, N actions."""
    from lfid.data.cache import StatusCache, existing_cache
    from lfid.tasks import tier_of_setup

    root, actions = Path(stage.options["status_root"]), stage.config.num_actions
    tier = tier_of_setup(stage.config.eval_setup)
    if not create:
        return existing_cache(root, actions, tier)
    version = pool.versions()["phyre"] if create and pool is not None else None
    return StatusCache(root, actions, create=create, phyre_version=version, tier=tier)


def make_scorer(stage: Stage):
    """The scorer an evaluation (or heat-map) stage ranks candidates with: a
    registered one (``lfid.scorers``) or the stage's trained run."""
    kind = stage.options.get("scorer", "model")
    if kind not in ("model", "degraded"):
        return _registered_scorer(stage)
    from lfid.scoring import DegradedClipScorer, ModelScorer, OnlineDqnScorer

    run = stage.output
    if kind == "degraded":
        from lfid.degrade import Degradation

        degrade = stage.options["degrade"]
        return DegradedClipScorer(run, Degradation(degrade["kind"], degrade["level"],
                                                   degrade.get("seed", 0)))
    if stage.options.get("online"):
        return OnlineDqnScorer(run, finetune_iterations=stage.options["online"])
    return ModelScorer(run)


def _registered_scorer(stage: Stage, must_exist: bool = True):
    """A registered scorer, given the status cache's rows of the stage's
    training tasks where it learns from them (None where the cache does not
    hold them yet and ``must_exist`` is False)."""
    from lfid.scorers import ScorerContext, build_scorer, scorer_entry, with_statuses

    config, name = stage.config, stage.options["scorer"]
    context = ScorerContext(config.eval_setup, config.fold, tuple(stage.tasks), config.candidates,
                            seed=stage.options.get("seed", 0), online=stage.options.get("online"))
    if scorer_entry(name).learns_from_statuses:
        from lfid.data.cache import StatusCache, existing_cache
        from lfid.tasks import tier_of_setup

        train = list(stage.options["train_tasks"])
        root, tier = Path(stage.options["status_root"]), tier_of_setup(config.eval_setup)
        if must_exist:
            cache = StatusCache(root, config.candidates, tier=tier)
        else:
            cache = existing_cache(root, config.candidates, tier)
            if cache is None or cache.missing(train):
                return None
        context = with_statuses(context, cache, train, f"{len(train)} training tasks")
    return build_scorer(name, context)


# (store, stage name) -> its evaluation folder, once known: naming it builds
# the scorer, which for a model loads its checkpoint, and the executors ask
# several times per stage (done? lock? record).
_EVAL_FOLDERS: dict = {}


def eval_folder(stage: Stage, store: Path, scorer=None) -> Optional[Path]:
    """An evaluation's folder, named by what is scored (so experiments
    share evaluations): None while a model's run is not trained."""
    key = (str(store), stage.name)
    if key in _EVAL_FOLDERS:
        return _EVAL_FOLDERS[key]
    if stage.output is not None and not trained(stage.output):
        return None
    if scorer is None and "train_tasks" in stage.options:  # it learns from their statuses
        scorer = _registered_scorer(stage, must_exist=False)
        if scorer is None:  # its training tasks' statuses are still to be cached
            return None
    scorer = scorer or make_scorer(stage)
    config = stage.config
    kind = scorer.name.split(":")[0]
    folder = store / "eval" / f"{kind}-{SHORT[config.eval_setup]}{config.fold}-" \
                              f"{config.fingerprint(scorer)}"
    _EVAL_FOLDERS[key] = folder
    return folder


def is_done(stage: Stage, store: Path) -> bool:
    """Whether the stage's output is complete in the store."""
    if stage.kind == STATUS_CACHE:
        cache = status_cache(stage)
        return cache is not None and not cache.missing(stage.tasks)
    if stage.kind == DATA:
        return (stage.output / "manifest.json").exists()
    if stage.kind == TRAIN:
        return trained(stage.output)
    if stage.kind == EVALUATE:
        folder = eval_folder(stage, store)
        return folder is not None and (folder / RESULTS_NAME).exists()
    if stage.kind in (HEATMAPS, DYNAMICS_ERROR):
        return stage.output.exists()
    raise ValueError(f"unknown stage kind {stage.kind!r}")


def lock_target(stage: Stage, store: Path) -> Path:
    """The output a stage claims before it works."""
    return eval_folder(stage, store) if stage.kind == EVALUATE else stage.output


def run_stage(stage: Stage, ws: Workspace) -> None:
    """Do the stage's work (its output is claimed by the caller)."""
    if stage.kind == STATUS_CACHE:
        from lfid.data.cache import build_status_cache

        build_status_cache(status_cache(stage, create=True, pool=ws.pool), stage.tasks, ws.pool,
                           progress=ws.progress, log=ws.log)
    elif stage.kind == DATA:
        from lfid.data.build import build_dataset

        cache = status_cache(stage)
        if cache is None:
            raise LfidError(f"The status cache that {stage.name} reads is missing from "
                            f"{stage.options['status_root']}; run the experiment again to "
                            f"build it.")
        build_dataset(stage.config, stage.output, cache, ws.pool,
                      progress=ws.progress, samples_root=ws.store / "samples", log=ws.log)
    elif stage.kind == TRAIN:
        from lfid.train import train

        if train(stage.config, stage.output, progress=ws.progress, log=ws.log)["interrupted"]:
            raise KeyboardInterrupt  # the checkpoint is saved; a rerun resumes it
    elif stage.kind == EVALUATE:
        from lfid.evaluate import evaluate

        scorer = make_scorer(stage)
        evaluate(scorer, stage.config, ws.pool, eval_folder(stage, ws.store, scorer),
                 progress=ws.progress, log=ws.log)
    elif stage.kind == HEATMAPS:
        _draw_heatmaps(stage, ws)
    elif stage.kind == DYNAMICS_ERROR:
        _measure_dynamics_error(stage)
    else:
        raise ValueError(f"unknown stage kind {stage.kind!r}")


def _draw_heatmaps(stage: Stage, ws: Workspace) -> None:
    from lfid.report.heatmap import task_map, write_heatmaps
    from lfid.scoring import ModelScorer

    scorer = ModelScorer(stage.output.parent)  # of first frames: the plan made sure
    setup = SHORT[stage.options["eval_setup"]]
    num_actions = stage.options["num_actions"]
    write_heatmaps([task_map(t, ws.pool, scorer, num_actions) for t in stage.tasks], stage.output,
                   title=f"{setup} test tasks: solving actions (left) beside the model's "
                         f"P(success) (right)")


def _measure_dynamics_error(stage: Stage) -> None:
    """exp5's error axis: the degraded test clips against the true ones, the
    same samples (``lfid.degrade.dynamics_error``)."""
    import numpy as np

    from lfid.data.dataset import PhyreSamples
    from lfid.degrade import dynamics_error

    frames = stage.options["num_frames"]
    truth, degraded = stage.options["truth"], stage.output.parent
    a, b = (PhyreSamples(folder, mode="clip", num_frames=frames) for folder in (truth, degraded))
    if a.manifest["counts"] != b.manifest["counts"]:
        raise LfidError(f"{degraded} does not hold the samples of {truth}; delete it and "
                        f"run again.")
    every = np.arange(len(a))
    write_json_atomic(stage.output, dynamics_error(a.colour_frames(every), b.colour_frames(every),
                                                   frames), indent=1)
