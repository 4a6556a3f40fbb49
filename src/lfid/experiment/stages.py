"""The kinds of stage: a class each, with what it does and when it is done.

Every kind answers the one interface the executors
(``lfid.experiment.executors``) call:

- ``done(store)``: whether its output is complete in the store;
- ``lock_target(store)``: the output it claims before it works (``lfid.locks``);
- ``run(workspace)``: do the work, through the stage's own module (status
  cache, datasets, training, evaluation, heat maps, exp5's dynamics error);
- ``cost(costs)``: what it spends, for the dry run (``lfid.experiment.costs``);
- ``describe(store, cost)``: its line in a dry run;
- ``resources`` and ``job()``: what it asks of a machine, and (where
  ``remote``) its work as a picklable job for an executor that runs it
  elsewhere; the other kinds run here, next to the simulator.

``STAGE_KINDS`` registers each kind by name (``stage_kind``). A stage keeps
no state outside itself: an evaluation remembers its own folder.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, ClassVar, Optional

from lfid.errors import LfidError
from lfid.evaluate import RESULTS_NAME
from lfid.experiment.resources import Job, Resources
from lfid.experiment.spec import SHORT
from lfid.files import read_json, write_json_atomic
from lfid.sim.simulator import Simulator

# Stage kinds, in the order a cell needs them.
STATUS_CACHE, DATA, TRAIN, EVALUATE, HEATMAPS, DYNAMICS_ERROR = (
    "build the status cache", "build data", "train", "evaluate", "draw heat maps",
    "measure the dynamics error")

# What a record keeps of an evaluation's results.json.
EVAL_FIELDS = ("auccess", "num_tasks", "solved", "candidates", "simulations_per_task", "seconds",
               "per_template")

# kind -> its Stage class.
STAGE_KINDS: dict = {}


def stage_kind(cls):
    """Register a Stage class under its ``kind``."""
    if cls.kind in STAGE_KINDS:
        raise LfidError(f"Two stage classes claim the kind {cls.kind!r}.")
    STAGE_KINDS[cls.kind] = cls
    return cls


@dataclass
class Workspace:
    """What stages run with: the simulator, the store, where lines go, and
    where each stage run here appends its wall time (``timings``: a JSON
    lines file, None for nowhere).

    scoring_pool: the simulator evaluations fetch their scoring inputs from
    (``lfid.sim.remembering``: one that remembers them, so that the seeds
    of a cell render and roll out their test candidates once); None: ``pool``.
    """

    pool: Simulator
    store: Path
    log: Callable[[str], None] = print
    progress: bool = True
    timings: Optional[Path] = None
    scoring_pool: Optional[Simulator] = None


@dataclass(frozen=True)
class Stage:
    """One unit of work with its output.

    name: unique in a plan: the output's folder name where the plan knows it.
    output: what the stage writes (a status cache's folder, a dataset or run
        folder, a heat-map file); for an evaluation, the run (or None for a
        registered scorer) whose scorer names the folder once it exists.
    needs: names of the stages that must be done before this one.
    config: the DataConfig, TrainConfig or EvalConfig the stage runs with
        (a status cache: its dataset's DataConfig).
    tasks: the task ids the stage works on.
    options: what else the kind needs (see each kind).
    resources: what one run of it asks of a machine.
    """

    kind: ClassVar[str] = ""
    remote: ClassVar[bool] = False  # whether job() gives its work to run elsewhere
    name: str
    output: Optional[Path]
    needs: tuple = ()
    config: object = None
    tasks: tuple = ()
    options: dict = field(default_factory=dict)
    resources: Resources = Resources()

    def done(self, store: Path) -> bool:
        raise NotImplementedError

    def run(self, ws: Workspace) -> None:
        raise NotImplementedError

    def lock_target(self, store: Path) -> Path:
        return self.output

    def cost(self, costs):
        """What the stage spends (an ``lfid.experiment.costs.Cost``), or None
        where the dry run does not cost it."""
        return None

    def describe(self, store: Path, cost=None) -> str:
        return self.name

    def job(self) -> Optional[Job]:
        return None


def store_of(home: Path) -> Path:
    """An lfid home's store: ``data/``, ``runs/``, ``eval/`` and ``samples/``
    under it, each output named by what made it (``data_folder`` and
    ``run_folder`` in ``lfid.experiment.plan``, ``eval_folder`` here), so the
    runner's stages and the command line find each other's."""
    return Path(home) / "store"


def samples_root(store: Path) -> Path:
    """The sample store every dataset of ``store`` is a list of tasks over."""
    return Path(store) / "samples"


def eval_folder(store: Path, scorer, config) -> Path:
    """An evaluation's folder in the store, from what is scored (the
    scorer's kind and the config's fingerprint of it). A shard of an
    evaluation is named apart."""
    kind = scorer.name.split(":")[0]
    index, count = config.shard
    return Path(store) / "eval" / (
        f"{kind}-{SHORT[config.eval_setup]}{config.fold}-{config.fingerprint(scorer)}"
        + (f"-shard{index}of{count}" if count > 1 else ""))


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
    version = pool.versions()["phyre"] if pool is not None else None
    return StatusCache(root, actions, create=create, phyre_version=version, tier=tier)


@stage_kind
@dataclass(frozen=True)
class StatusCacheStage(Stage):
    """The statuses of ``tasks`` x ``config.num_actions`` actions.
    options: {"status_root"}."""

    kind: ClassVar[str] = STATUS_CACHE

    def done(self, store: Path) -> bool:
        cache = status_cache(self)
        return cache is not None and not cache.missing(self.tasks)

    def run(self, ws: Workspace) -> None:
        from lfid.data.cache import build_status_cache

        build_status_cache(status_cache(self, create=True, pool=ws.pool), self.tasks, ws.pool,
                           progress=ws.progress, log=ws.log, use_shipped=True)

    def cost(self, costs):
        return costs.status_cache(self)

    def describe(self, store: Path, cost=None) -> str:
        actions = self.config.num_actions
        cache = status_cache(self)
        count = len(cache.missing(self.tasks) if cache is not None else self.tasks)
        return (f"{count} {self.config.split} tasks x {actions} actions "
                f"({cost.simulations:,} simulations, the shipped statuses' check included, "
                f"unless a larger cache or phyre's own holds them)")


@stage_kind
@dataclass(frozen=True)
class DataStage(Stage):
    """A dataset folder of ``tasks`` from the status cache.
    options: {"status_root"}."""

    kind: ClassVar[str] = DATA

    def done(self, store: Path) -> bool:
        return (self.output / "manifest.json").exists()

    def run(self, ws: Workspace) -> None:
        from lfid.data.build import build_dataset

        cache = status_cache(self)
        if cache is None:
            raise LfidError(f"The status cache that {self.name} reads is missing from "
                            f"{self.options['status_root']}; run the experiment again to "
                            f"build it.")
        build_dataset(self.config, self.output, cache, ws.pool,
                      progress=ws.progress, samples_root=samples_root(ws.store), log=ws.log)

    def cost(self, costs):
        return costs.data(self)


@stage_kind
@dataclass(frozen=True)
class TrainStage(Stage):
    """A trained run folder of ``config`` (a TrainConfig); its job trains it
    anywhere the store is seen (a Ray task, a Slurm job)."""

    kind: ClassVar[str] = TRAIN
    remote: ClassVar[bool] = True

    def done(self, store: Path) -> bool:
        return trained(self.output)

    def run(self, ws: Workspace) -> None:
        from lfid.train import train

        if train(self.config, self.output, progress=ws.progress, log=ws.log)["interrupted"]:
            raise KeyboardInterrupt  # the checkpoint is saved; a rerun resumes it

    def job(self) -> Job:
        from lfid.train_job import train_job

        # Its weight: steps x frames a sample, which orders the cpu runs'
        # costs (an 8-frame clip's step costs about 8 first frames').
        config = self.config
        weight = (config.max_steps or 1000 * config.epochs) * max(1, config.num_frames)
        return Job(train_job, (asdict(config), str(self.output), max(1, self.resources.gpus)),
                   self.resources, weight=float(weight))


@stage_kind
@dataclass(frozen=True)
class EvaluateStage(Stage):
    """AUCCESS of a scorer on ``tasks``, in a folder named by what is scored
    (so experiments share evaluations).

    options: {"scorer": a registered name | "model" | "degraded", "seed",
    "online" (DQN-O's fine-tune iterations, MEM-O's weight), "degrade",
    "train_config" (a model's, before it is trained), "status_root" and
    "train_tasks" (a scorer that learns from the training statuses)}."""

    kind: ClassVar[str] = EVALUATE
    # store -> the folder, once known: naming it builds the scorer, which for
    # a model loads its checkpoint, and an executor asks several times.
    _folders: dict = field(default_factory=dict, compare=False, repr=False)

    def scorer(self, must_exist: bool = True):
        """The scorer that ranks the candidates: a registered one
        (``lfid.scorers``) or the stage's trained run. None where a scorer
        that learns from training statuses finds them not cached yet and
        ``must_exist`` is False."""
        kind = self.options.get("scorer", "model")
        if kind not in ("model", "degraded"):
            return self._registered_scorer(must_exist)
        from lfid.scoring import DegradedClipScorer, ModelScorer, OnlineDqnScorer

        if kind == "degraded":
            from lfid.degrade import Degradation

            degrade = self.options["degrade"]
            return DegradedClipScorer(self.output, Degradation(degrade["kind"], degrade["level"],
                                                               degrade.get("seed", 0)))
        if self.options.get("online"):
            return OnlineDqnScorer(self.output, finetune_iterations=self.options["online"])
        return ModelScorer(self.output)

    def _registered_scorer(self, must_exist: bool):
        from lfid.scorers import ScorerContext, build_scorer, scorer_entry, with_statuses

        config, name = self.config, self.options["scorer"]
        context = ScorerContext(config.eval_setup, config.fold, tuple(self.tasks),
                                config.candidates, seed=self.options.get("seed", 0),
                                online=self.options.get("online"))
        if scorer_entry(name).learns_from_statuses:
            from lfid.data.cache import StatusCache, existing_cache
            from lfid.tasks import tier_of_setup

            train = list(self.options["train_tasks"])
            root, tier = Path(self.options["status_root"]), tier_of_setup(config.eval_setup)
            if must_exist:
                cache = StatusCache(root, config.candidates, tier=tier)
            else:
                cache = existing_cache(root, config.candidates, tier)
                if cache is None or cache.missing(train):
                    return None
            context = with_statuses(context, cache, train, f"{len(train)} training tasks")
        return build_scorer(name, context)

    def folder(self, store: Path, scorer=None) -> Optional[Path]:
        """The evaluation's folder, named by its scorer's fingerprint: None
        while a model's run is not trained (or a learning scorer's training
        statuses are not cached)."""
        key = str(store)
        if key in self._folders:
            return self._folders[key]
        if self.output is not None and not trained(self.output):
            return None
        if scorer is None:
            scorer = self.scorer(must_exist=False)
            if scorer is None:  # its training tasks' statuses are still to be cached
                return None
        folder = eval_folder(store, scorer, self.config)
        self._folders[key] = folder
        return folder

    def done(self, store: Path) -> bool:
        folder = self.folder(store)
        return folder is not None and (folder / RESULTS_NAME).exists()

    def lock_target(self, store: Path) -> Path:
        return self.folder(store)

    def run(self, ws: Workspace) -> None:
        from lfid.evaluate import evaluate

        scorer = self.scorer()
        pool = ws.scoring_pool or ws.pool
        evaluate(scorer, self.config, pool, self.folder(ws.store, scorer),
                 progress=ws.progress, log=ws.log)

    def cost(self, costs):
        return costs.evaluation(self)

    def describe(self, store: Path, cost=None) -> str:
        ranks = f", ranking {self.config.candidates:,} candidates a task"
        online = self.options.get("online")
        if online:  # lfid.online: PHYRE's DQN-O and MEM-O
            ranks += (f", online: {online:g} test-simulation weight (MEM-O)"
                      if self.options.get("scorer") == "mem" else
                      f", online: {online} fine-tune iterations a task (DQN-O)")
        folder = self.folder(store)
        if folder is not None:
            return folder.name + ranks
        return (f"{self.output.name} once trained" if self.output is not None
                else f"{self.name} once its training tasks' statuses are cached") + ranks


@stage_kind
@dataclass(frozen=True)
class HeatmapsStage(Stage):
    """A figure of P(success) over actions on a few test tasks, beside the
    truth, by the run ``output.parent`` (of first frames or scenes).
    options: {"eval_setup", "num_actions"}."""

    kind: ClassVar[str] = HEATMAPS

    def done(self, store: Path) -> bool:
        return self.output.exists()

    def run(self, ws: Workspace) -> None:
        from lfid.report.heatmap import task_map, write_heatmaps
        from lfid.scoring import ModelScorer

        scorer = ModelScorer(self.output.parent)  # of first frames: the plan made sure
        setup = SHORT[self.options["eval_setup"]]
        num_actions = self.options["num_actions"]
        write_heatmaps([task_map(t, ws.pool, scorer, num_actions) for t in self.tasks],
                       self.output,
                       title=f"{setup} test tasks: solving actions (left) beside the model's "
                             f"P(success) (right)")


@stage_kind
@dataclass(frozen=True)
class DynamicsErrorStage(Stage):
    """exp5's error axis: the degraded test clips (``output.parent``) against
    the true ones, the same samples (``lfid.degrade.dynamics_error``).
    options: {"truth": the true test data, "num_frames"}."""

    kind: ClassVar[str] = DYNAMICS_ERROR

    def done(self, store: Path) -> bool:
        return self.output.exists()

    def run(self, ws: Workspace) -> None:
        import numpy as np

        from lfid.data.dataset import PhyreSamples
        from lfid.degrade import dynamics_error

        frames = self.options["num_frames"]
        truth, degraded = self.options["truth"], self.output.parent
        a, b = (PhyreSamples(folder, mode="clip", num_frames=frames)
                for folder in (truth, degraded))
        if a.manifest["counts"] != b.manifest["counts"]:
            raise LfidError(f"{degraded} does not hold the samples of {truth}; delete it and "
                            f"run again.")
        every = np.arange(len(a))
        write_json_atomic(self.output, dynamics_error(a.colour_frames(every),
                                                      b.colour_frames(every), frames), indent=1)
