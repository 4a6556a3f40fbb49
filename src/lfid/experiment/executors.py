"""Executors: three ways to run one plan (``lfid.experiment.plan``).

- ``LocalExecutor`` runs each cell's stages here, in order, each claimed with
  a lock first (``lfid.locks``), so that several drivers on one store run
  each stage once: the others wait for it, or find it done. The record is
  rewritten after each finished cell, so an interruption loses at most the
  stage in progress, and that one resumes from what it wrote.
- ``DryRunExecutor`` walks the same plan and lists the stages that are not
  done, with what they cost (``lfid.experiment.costs``); it runs and writes
  nothing.
- ``RayExecutor`` trains the runs as Ray tasks that depend on one another
  as their stages do (serial AD's predictor first), side by side as the
  cluster allows, retried where a node dies (the retry resumes from the
  run's checkpoint); the other stages run as the local executor's, their
  simulations on the cluster through a ``RaySimulatorPool``.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Optional

from lfid.experiment.costs import CostModel, measure_rates, plan_lines
from lfid.experiment.plan import (DATA, EVALUATE, STATUS_CACHE, TRAIN, CellPlan, Plan,
                                  plan_experiment)
from lfid.experiment.records import (RECORD, CellRecord, experiment_folder, stored_rows,
                                     write_record)
from lfid.experiment.spec import SHORT, Experiment, Scale
from lfid.experiment.stages import (EVAL_FIELDS, Workspace, eval_folder, is_done, lock_target,
                                    run_stage)
from lfid.files import read_json
from lfid.locks import claim
from lfid.sim.simulator import Simulator

# How often Ray retries a training task whose worker or node died.
TRAIN_RETRIES = 3


def cell_record(plan: Plan, cell_plan: CellPlan, store: Path) -> CellRecord:
    """A finished cell's record, from its stages' outputs."""
    cell, stages = cell_plan.cell, plan.stages
    base = dict(cell=cell.id, label=cell.label, eval_setup=cell_plan.eval_setup,
                fold=cell_plan.fold)
    evaluation = None
    if cell_plan.evaluate:
        folder = eval_folder(stages[cell_plan.evaluate], store)
        results = read_json(folder / "results.json")
        evaluation = {"folder": str(folder), **{k: results[k] for k in EVAL_FIELDS}}
    if cell.scorer is not None:
        return CellRecord(**base, eval=evaluation)
    run, train_data = stages[cell_plan.train].output, stages[cell_plan.train_data].output
    summary, manifest = read_json(run / "summary.json"), read_json(train_data / "manifest.json")
    extra = {}
    if cell.degrade is not None:
        extra = dict(degrade=cell.degrade,
                     dynamics_error=read_json(stages[cell_plan.dynamics_error].output))
    heatmaps = None
    if cell_plan.heatmaps and stages[cell_plan.heatmaps].output.exists():
        heatmaps = str(stages[cell_plan.heatmaps].output)
    return CellRecord(**base, **extra, run=str(run), train_data=str(train_data),
                      train_seconds=summary["seconds"], test=summary["test"],
                      resolution=manifest["config"]["resolution"],
                      train_tasks=len(manifest["tasks"]), eval=evaluation, heatmaps=heatmaps)


def _progress_line(plan: Plan, index: int, cell_plan: CellPlan) -> str:
    return (f"[{index}/{len(plan.cells)}] {plan.experiment.name} {cell_plan.cell.id}: "
            f"{SHORT[cell_plan.eval_setup]} fold {cell_plan.fold}")


class LocalExecutor:
    """Runs a plan's stages in this process, each claimed before it runs.

    stages_run: (kind, name) of every stage this executor ran (not reused,
    not run by another driver)."""

    def __init__(self, workspace: Workspace):
        self.ws = workspace
        self.stages_run: list = []
        self._done: set = set()

    def ensure(self, stage) -> None:
        """Run ``stage`` unless it is done; wait for a driver that holds it."""
        if stage.name in self._done:
            return
        store = self.ws.store
        if not is_done(stage, store):
            done = lambda: is_done(stage, store)  # noqa: E731
            with claim(lock_target(stage, store), f"{stage.kind} {stage.name}", done,
                       self.ws.log) as mine:
                if mine:
                    self.ws.log(f"  {stage.kind}: {stage.name}")
                    self.stages_run.append((stage.kind, stage.name))
                    run_stage(stage, self.ws)
        self._done.add(stage.name)

    def run(self, plan: Plan, on_record: Callable[[CellRecord], None]) -> None:
        for index, cell_plan in enumerate(plan.cells, 1):
            self.ws.log(_progress_line(plan, index, cell_plan))
            for stage in plan.of_cell(cell_plan):
                self.ensure(stage)
            on_record(cell_record(plan, cell_plan, self.ws.store))


class DryRunExecutor:
    """Lists the stages of a plan that are not done, with their costs; runs
    nothing and writes nothing."""

    def __init__(self, store: Path, pool: Simulator, log: Callable[[str], None] = print):
        self.store, self.pool, self.log = Path(store), pool, log
        self.stages_run: list = []  # what would run
        self.costs: dict = {}

    def _describe(self, stage, cost) -> str:
        if stage.kind == STATUS_CACHE:
            count = cost.simulations // stage.config.num_actions
            return (f"{count} {stage.config.split} tasks x {stage.config.num_actions} actions "
                    f"({cost.simulations:,} simulations unless a larger cache or phyre's own "
                    f"holds them)")
        if stage.kind == EVALUATE:
            ranks = f", ranking {stage.config.candidates:,} candidates a task"
            online = stage.options.get("online")
            if online:  # lfid.online: PHYRE's DQN-O and MEM-O
                ranks += (f", online: {online:g} test-simulation weight (MEM-O)"
                          if stage.options.get("scorer") == "mem" else
                          f", online: {online} fine-tune iterations a task (DQN-O)")
            folder = eval_folder(stage, self.store)
            if folder is not None:
                return folder.name + ranks
            return (f"{stage.output.name} once trained" if stage.output is not None
                    else f"{stage.name} once its training tasks' statuses are cached") + ranks
        return stage.name

    def run(self, plan: Plan, on_record: Optional[Callable] = None) -> None:
        costs, listed = CostModel(self.store), set()
        for index, cell_plan in enumerate(plan.cells, 1):
            self.log(_progress_line(plan, index, cell_plan))
            for stage in plan.of_cell(cell_plan):
                if stage.name in listed or is_done(stage, self.store):
                    continue
                listed.add(stage.name)
                cost = costs.cost(stage)
                name = self._describe(stage, cost)
                self.log(f"  would {stage.kind}: {name}")
                self.stages_run.append((stage.kind, name))
                if cost is not None:
                    self.costs[(stage.kind, name)] = cost
        if self.costs:
            for line in plan_lines(self.costs, measure_rates(self.pool)):
                self.log(line)


def ray_train_task(ray, gpus: int):
    """The Ray task that trains one run: ``gpus`` GPUs (DDP over them) and a
    CPU per GPU (at least one), retried where its worker or node dies."""
    from lfid.train_job import train_after

    return ray.remote(train_after).options(num_gpus=gpus, num_cpus=max(1, gpus),
                                            max_retries=TRAIN_RETRIES, retry_exceptions=False)


class RayExecutor(LocalExecutor):
    """Trains every missing run as a Ray task, then runs the rest locally.

    gpus_per_cell: GPUs each training task asks for (default: 1 at the paper
    scale, none at cpu). The store must be a folder every node sees (a shared
    file system). The pool should be a RaySimulatorPool, whose actors are
    released while the training tasks run, so that they get the CPUs."""

    def __init__(self, workspace: Workspace, gpus_per_cell: Optional[int] = None):
        super().__init__(workspace)
        self.gpus_per_cell = gpus_per_cell

    def train_all(self, plan: Plan) -> None:
        from lfid.sim.ray_pool import require_ray

        ray = require_ray()
        gpus = self.gpus_per_cell
        if gpus is None:
            gpus = 1 if plan.scale.model_preset == "paper" else 0
        job = ray_train_task(ray, gpus)
        trains = [s for s in plan.stages.values() if s.kind == TRAIN]
        # The data every missing run needs, simulated here through the pool.
        missing = [s for s in trains if not is_done(s, self.ws.store)]
        for stage in missing:
            for need in plan.needed_by(stage.name):
                if need.kind in (STATUS_CACHE, DATA):
                    self.ensure(need)
        refs = {}
        for stage in missing:  # in plan order: a predictor's run before its AD cell
            after = [refs[n] for n in stage.needs if n in refs]
            self.ws.log(f"  train on Ray: {stage.name}")
            self.stages_run.append(("train on Ray", stage.name))
            refs[stage.name] = job.remote(asdict(stage.config), str(stage.output),
                                          max(1, gpus), *after)
        if refs:
            self.ws.pool.release()  # the simulator actors' CPUs go to the training tasks
        for summary in ray.get(list(refs.values())):
            if summary["interrupted"]:
                raise KeyboardInterrupt  # a checkpoint is saved; a rerun resumes it

    def run(self, plan: Plan, on_record: Callable[[CellRecord], None]) -> None:
        self.train_all(plan)
        super().run(plan, on_record)


def run_experiment(experiment: Experiment, scale: Scale, home: Path, cache_dir: Path,
                   pool: Simulator, setups: Optional[tuple] = None,
                   folds: Optional[tuple] = None, log: Callable = print, progress: bool = True,
                   dry_run: bool = False, status_root: Optional[Path] = None,
                   pretrained: Optional[dict] = None, compile: bool = False, ray: bool = False,
                   gpus_per_cell: Optional[int] = None, holdout: str = "test") -> tuple:
    """Plan the experiment and run every missing stage; returns (the
    experiment's folder, the (kind, name) of the stages run).

    folds: default the scale's (paper: all ten), else the experiment file's.
    dry_run: list the stages that would run and their costs; write nothing.
    status_root: where status caches live (default cache_dir/status).
    pretrained: model family -> weights source for every cell of that family.
    compile: torch.compile every trained cell.
    ray: train the runs as Ray tasks (``RayExecutor``); give ``pool`` a
        RaySimulatorPool so that the simulation stages use the cluster too.
    holdout: "dev" tunes a recipe: cells train on the fold's train split and
        are tested on its dev split (the test split is not touched), and the
        record goes to ``<name>-<scale>-dev``.
    """
    # Absolute, so that the record's paths mean the same from any folder
    # (lfid.files.stored_path reads a relative one as an archive's).
    home = Path(home).absolute()
    status_root = Path(status_root or Path(cache_dir) / "status")
    plan = plan_experiment(experiment, scale, home, status_root, setups, folds, holdout,
                           pretrained, compile)
    folder = experiment_folder(home, plan.experiment, scale, holdout)
    started = time.perf_counter()
    if dry_run:
        executor = DryRunExecutor(home / "store", pool, log)
        executor.run(plan)
    else:
        workspace = Workspace(pool=pool, store=home / "store", log=log, progress=progress)
        executor = RayExecutor(workspace, gpus_per_cell) if ray else LocalExecutor(workspace)
        path = folder / RECORD
        rows = stored_rows(path)

        def on_record(record: CellRecord) -> None:
            rows[(record.cell, record.eval_setup, record.fold)] = record
            write_record(path, plan.experiment, scale, rows, holdout, log)

        executor.run(plan, on_record)
    verb = "would run" if dry_run else "run"
    log(f"{plan.experiment.name}: {len(executor.stages_run)} stages {verb}, the rest reused, "
        f"{time.perf_counter() - started:.0f} s")
    return folder, executor.stages_run

