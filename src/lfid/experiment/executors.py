"""Executors: four ways to run one plan (``lfid.experiment.plan``), each
through the stages' own interface (``lfid.experiment.stages.Stage``: done,
lock_target, run, cost, describe, resources, job) and nothing else.

- ``LocalExecutor`` runs each cell's stages here, in order, each claimed with
  a lock first (``lfid.locks``), so that several drivers on one store run
  each stage once: the others wait for it, or find it done. The record is
  rewritten after each finished cell, so an interruption loses at most the
  stage in progress, and that one resumes from what it wrote.
- ``DryRunExecutor`` walks the same plan and lists the stages that are not
  done, with what they cost (``lfid.experiment.costs``); it runs and writes
  nothing.
- ``ProcessExecutor`` sends every stage that has a job (training) to N
  worker processes on this machine, side by side on cores // N torch
  threads each, the longest first (a job that needs another's output waits
  for it), then runs the rest as the local executor does. Once every job
  has started, a process that has none left frees its cores for the
  driver: it runs the ready stages of the cells already trained (their
  evaluations, heat maps) while the last jobs train. On 2 cores two
  trainings side by side on a thread each finish 1.14-1.37x sooner than
  one after the other on both (docs/measurements.md): a small model does
  not keep two threads busy.
- ``RayExecutor`` sends every stage that has a job (training) to Ray as a
  task that depends on the tasks of the stages it needs (serial AD's
  predictor first), side by side as the cluster allows, retried where a
  node dies (the retry resumes from the run's checkpoint); the other stages
  run as the local executor's, their simulations on the cluster through a
  ``RaySimulatorPool``.
- ``SubmititExecutor`` sends the same jobs to Slurm through submitit, in
  waves (a job whose stage needs another job's output waits for it), then
  runs the rest here.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace
from pathlib import Path
from typing import Callable, Optional, Protocol

from lfid.errors import LfidError
from lfid.experiment.costs import CostModel, measure_rates, plan_lines
from lfid.experiment.options import ExperimentOptions, SlurmSettings
from lfid.experiment.plan import CellPlan, Plan, plan_experiment
from lfid.experiment.records import (RECORD, STAGE_TIMES, CellRecord, experiment_folder,
                                     stored_rows, write_record)
from lfid.experiment.resources import Job, Resources, run_job
from lfid.experiment.spec import SHORT, Experiment, Scale
from lfid.experiment.stages import EVAL_FIELDS, Workspace, store_of
from lfid.files import read_json
from lfid.locks import claim
from lfid.sim.pool import usable_cores
from lfid.sim.remembering import RememberingSimulator
from lfid.stopping import signal_when_parent_dies
from lfid.sim.simulator import Simulator

# How often Ray retries a job whose worker or node died.
TRAIN_RETRIES = 3


class Executor(Protocol):
    """Runs a plan's missing stages, handing each finished cell's record to
    ``on_record``. stages_run: (kind, name) of each stage it ran (or, for a
    dry run, would run); seconds: the wall seconds of those it ran here, by
    kind."""

    stages_run: list
    seconds: dict

    def run(self, plan: Plan, on_record: Callable[[CellRecord], None]) -> None: ...


def cell_record(plan: Plan, cell_plan: CellPlan, store: Path) -> CellRecord:
    """A finished cell's record, from its stages' outputs."""
    cell, stages = cell_plan.cell, plan.stages
    base = dict(cell=cell.id, label=cell.label, eval_setup=cell_plan.eval_setup,
                fold=cell_plan.fold)
    evaluation = None
    if cell_plan.evaluate:
        folder = stages[cell_plan.evaluate].folder(store)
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
    """Runs a plan's stages in this process, each claimed before it runs."""

    def __init__(self, workspace: Workspace):
        self.ws = workspace
        self.stages_run: list = []
        self.seconds: dict = {}  # wall seconds of the stages run here, by kind
        self._done: set = set()

    def ensure(self, stage) -> None:
        """Run ``stage`` unless it is done; wait for a driver that holds it."""
        if stage.name in self._done:
            return
        store = self.ws.store
        if not stage.done(store):
            with claim(stage.lock_target(store), f"{stage.kind} {stage.name}",
                       lambda: stage.done(store), self.ws.log) as mine:
                if mine:
                    self.ws.log(f"  {stage.kind}: {stage.name}")
                    self.stages_run.append((stage.kind, stage.name))
                    started = time.perf_counter()
                    stage.run(self.ws)
                    self._timed(stage, time.perf_counter() - started)
        self._done.add(stage.name)

    def _timed(self, stage, seconds: float) -> None:
        """Count a finished stage's wall time, and append it to the
        workspace's timings file (kept across resumed runs)."""
        self.seconds[stage.kind] = self.seconds.get(stage.kind, 0.0) + seconds
        if self.ws.timings is not None:
            with open(self.ws.timings, "a") as out:
                out.write(json.dumps({"kind": stage.kind, "name": stage.name,
                                      "seconds": round(seconds, 1)}) + "\n")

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
        self.seconds: dict = {}  # it runs nothing
        self.costs: dict = {}

    def run(self, plan: Plan, on_record: Optional[Callable] = None) -> None:
        costs, listed = CostModel(self.store), set()
        for index, cell_plan in enumerate(plan.cells, 1):
            self.log(_progress_line(plan, index, cell_plan))
            for stage in plan.of_cell(cell_plan):
                if stage.name in listed or stage.done(self.store):
                    continue
                listed.add(stage.name)
                cost = stage.cost(costs)
                name = stage.describe(self.store, cost)
                self.log(f"  would {stage.kind}: {name}")
                self.stages_run.append((stage.kind, name))
                if cost is not None:
                    self.costs[(stage.kind, name)] = cost
        if self.costs:
            for line in plan_lines(self.costs, measure_rates(self.pool)):
                self.log(line)


class OffloadingExecutor(LocalExecutor):
    """A local executor that first sends every missing stage with a job
    (``Stage.job``) elsewhere, after making here the stages those need that
    have none (status caches and datasets, next to the simulator); then it
    runs the rest of the plan here, finding the sent ones done.

    Subclasses say how jobs are sent (``send``)."""

    verb = "send"

    def __init__(self, workspace: Workspace, gpus_per_job: Optional[int] = None):
        super().__init__(workspace)
        self.gpus_per_job = gpus_per_job
        self.sent: dict = {}  # stage name -> the stage whose job was sent

    def job_of(self, stage) -> Job:
        if self.gpus_per_job is not None:  # the caller's override of the stage's GPUs
            stage = replace(stage, resources=replace(stage.resources, gpus=self.gpus_per_job))
        return stage.job()

    def offload(self, plan: Plan) -> None:
        store = self.ws.store
        missing = [s for s in plan.stages.values() if s.remote and not s.done(store)]
        for stage in missing:
            for need in plan.needed_by(stage.name):
                if not need.remote:
                    self.ensure(need)
        jobs = {}
        for stage in missing:  # in plan order: a predictor's run before its AD cell
            after = [n for n in stage.needs if n in jobs]
            self.ws.log(f"  {stage.kind} on {self.verb}: {stage.name}")
            self.stages_run.append((f"{stage.kind} on {self.verb}", stage.name))
            jobs[stage.name] = (self.job_of(stage), after)
            self.sent[stage.name] = stage
        if jobs:
            self.ws.pool.release()  # the simulator's CPUs go to the jobs
            results = self.send(jobs, idle=lambda: self.run_a_ready_stage(plan))
            if any(isinstance(r, dict) and r.get("interrupted") for r in results):
                raise KeyboardInterrupt  # a checkpoint is saved; a rerun resumes it

    def send(self, jobs: dict, idle: Optional[Callable[[], bool]] = None) -> list:
        """Run ``jobs`` ({stage name: (Job, names of the jobs it waits for)})
        and return their results. idle: what this machine may do while a
        share of its cores has no job left to run (a ready stage of this
        plan; True if it ran one); executors whose jobs run elsewhere leave
        it uncalled."""
        raise NotImplementedError

    def run_a_ready_stage(self, plan: Plan) -> bool:
        """Run here the first stage, in the plan's cell order, that does not
        run as a job and whose cell's stages before it are done (a trained
        cell's evaluation, or a cell that trains nothing); False if none is.
        A stage run this way is what the later walk of the plan finds done:
        the same stage, on the same threads, so the same result."""
        store = self.ws.store
        for cell_plan in plan.cells:
            for stage in plan.of_cell(cell_plan):
                if stage.name in self._done:
                    continue
                if stage.done(store):  # once found done, not asked again on the next walk
                    self._done.add(stage.name)
                    continue
                if stage.remote:  # its job is still running: so is the rest of this cell
                    break
                self.ensure(stage)
                return True
        return False

    def run(self, plan: Plan, on_record: Callable[[CellRecord], None]) -> None:
        self.offload(plan)
        super().run(plan, on_record)


# The driver's pid, in a worker process of ProcessExecutor (``start_worker``).
_DRIVER: Optional[int] = None


def start_worker() -> None:
    """In each worker process: SIGTERM when the driver dies (a training saves
    its checkpoint and stops), and remember the driver."""
    global _DRIVER
    _DRIVER = os.getppid()
    signal_when_parent_dies(signal.SIGTERM)


def timed_job(job: Job) -> tuple:
    """(``run_job(job)``, its wall seconds), in a worker process. If the
    driver died meanwhile, nobody waits for the result: the worker exits
    instead of waiting for a next job that will never come."""
    started = time.perf_counter()
    result = run_job(job)
    if _DRIVER is not None and os.getppid() != _DRIVER:
        os._exit(1)
    return result, time.perf_counter() - started


class ProcessExecutor(OffloadingExecutor):
    """Sends every missing job to ``workers`` processes on this machine, on
    cores // workers torch threads each, then runs the rest here.

    The jobs that can start (those they wait for are done) start longest
    first (``Job.weight``), so that a long one does not start last and run
    alone. The processes are spawned, not forked: a fork would copy this
    process's simulator pipes and torch's thread pool."""

    verb = "processes"

    def __init__(self, workspace: Workspace, workers: int, cores: Optional[int] = None):
        super().__init__(workspace)
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise LfidError(f"workers must be a positive integer, got {workers!r}.")
        self.workers = workers
        self.threads = max(1, (cores or usable_cores()) // workers)

    def job_of(self, stage) -> Job:
        job = super().job_of(stage)
        return replace(job, resources=replace(job.resources, cpus=self.threads))

    def send(self, jobs: dict, idle: Optional[Callable[[], bool]] = None) -> list:
        waiting, running, results = dict(jobs), {}, {}
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(self.workers, len(jobs)), mp_context=context,
                                 initializer=start_worker) as processes:
            while waiting or running:
                ready = [n for n, (_, after) in waiting.items()
                         if all(a in results for a in after)]
                # A free process takes the heaviest job that can start; none is queued,
                # so one that becomes ready later (serial AD) is not behind lighter ones.
                for name in sorted(ready, key=lambda n: -waiting[n][0].weight):
                    if len(running) == self.workers:
                        break
                    running[processes.submit(timed_job, waiting.pop(name)[0])] = name
                if not running:
                    raise LfidError(f"The jobs {', '.join(waiting)} wait for jobs that are "
                                    f"not among them.")
                # Every job has started and a process is free (the last long jobs of a
                # plan): that share of the cores runs a ready stage here meanwhile, on
                # this process's own threads, so its result is what it would be later.
                # Not while a job waits: the stage would hold back its start.
                ran = (idle is not None and not waiting and len(running) < self.workers
                       and idle())
                finished, _ = wait(running, timeout=0 if ran else None,
                                   return_when=FIRST_COMPLETED)
                for future in finished:
                    name = running.pop(future)
                    # A failed job raises here; leaving the block waits for the running
                    # ones (on Ctrl-C each saves its checkpoint), and starts no other.
                    results[name], seconds = future.result()
                    self.ws.log(f"  done in a process ({seconds:.0f} s): {name}")
                    if name in self.sent:
                        self._timed(self.sent[name], seconds)
        return [results[name] for name in jobs]


def run_job_after(job: Job, *after):
    """``run_job``, as a Ray task that starts once the tasks whose results
    are ``after`` have finished (serial AD trains after its predictor)."""
    return run_job(job)


def ray_job_task(ray, resources: Resources):
    """The Ray task that runs a job (``run_job_after``) on ``resources``' GPUs
    and CPUs, retried where its worker or node dies."""
    return ray.remote(run_job_after).options(num_gpus=resources.gpus, num_cpus=resources.cpus,
                                             max_retries=TRAIN_RETRIES, retry_exceptions=False)


class RayExecutor(OffloadingExecutor):
    """Sends every missing job to Ray, then runs the rest locally.

    gpus_per_job: GPUs each job asks for, over its stage's resources. The
    store must be a folder every node sees (a shared file system). The pool
    should be a RaySimulatorPool, whose actors are released while the jobs
    run, so that they get the CPUs."""

    verb = "Ray"

    def send(self, jobs: dict, idle: Optional[Callable[[], bool]] = None) -> list:
        from lfid.sim.ray_pool import require_ray

        ray = require_ray()
        refs = {}
        for name, (job, after) in jobs.items():
            refs[name] = ray_job_task(ray, job.resources).remote(job, *[refs[a] for a in after])
        return ray.get(list(refs.values()))


def require_submitit():
    try:
        import submitit
    except ImportError:
        raise LfidError("Running on Slurm needs submitit: pip install 'lfid[slurm]'.") from None
    return submitit


class SubmititExecutor(OffloadingExecutor):
    """Sends every missing job to Slurm through submitit, a job per stage
    with its stage's resources, in waves (a job waits for the wave of the
    jobs it needs), then runs the rest here. The store must be a folder
    every node sees."""

    verb = "Slurm"

    def __init__(self, workspace: Workspace, settings: SlurmSettings,
                 gpus_per_job: Optional[int] = None):
        super().__init__(workspace, gpus_per_job)
        self.settings = settings

    def _executor(self, job: Job):
        submitit, settings = require_submitit(), self.settings
        folder = settings.folder or self.ws.store.parent / "slurm"
        executor = submitit.AutoExecutor(folder=str(folder) + "/%j", cluster=settings.cluster)
        slurm = dict(settings.extra)
        if settings.partition:
            slurm["slurm_partition"] = settings.partition
        if settings.account:
            slurm["slurm_account"] = settings.account
        resources = job.resources
        executor.update_parameters(name="lfid", timeout_min=int(resources.hours * 60),
                                   mem_gb=resources.memory_gb, cpus_per_task=resources.cpus,
                                   gpus_per_node=resources.gpus, tasks_per_node=1, nodes=1,
                                   **slurm)
        return executor

    def send(self, jobs: dict, idle: Optional[Callable[[], bool]] = None) -> list:
        wave = {}
        for name, (_, after) in jobs.items():  # in plan order: what it waits for comes first
            wave[name] = 1 + max((wave[a] for a in after), default=-1)
        results = {}
        for number in sorted(set(wave.values())):
            submitted = {name: self._executor(job).submit(run_job, job)
                         for name, (job, _) in jobs.items() if wave[name] == number}
            for name, handle in submitted.items():
                self.ws.log(f"  waiting for Slurm job {handle.job_id}: {name}")
                try:
                    results[name] = handle.result()
                except Exception as error:  # submitit's FailedJobError: the job's own lines
                    raise LfidError(f"The Slurm job {handle.job_id} of {name} failed; its log "
                                    f"is in {handle.paths.stderr}: "
                                    f"{str(error).strip().splitlines()[-1][:300]}") from None
        return [results[name] for name in jobs]


def run_experiment(experiment: Experiment, scale: Scale, home: Path, cache_dir: Path,
                   pool: Simulator, options: Optional[ExperimentOptions] = None,
                   log: Callable = print) -> tuple:
    """Plan the experiment and run every missing stage; returns (the
    experiment's folder, the (kind, name) of the stages run).

    options: how it runs (``ExperimentOptions``: setups, folds, holdout, dry
        run, executor, ...); None: the defaults.
    """
    options = options or ExperimentOptions()
    # Absolute, so that the record's paths mean the same from any folder
    # (lfid.files.stored_path reads a relative one as an archive's).
    home = Path(home).absolute()
    status_root = Path(options.status_root or Path(cache_dir) / "status")
    holdout = options.holdout
    plan = plan_experiment(experiment, scale, home, status_root, options.setups, options.folds,
                           holdout, options.pretrained, options.compile, options.cells)
    folder = experiment_folder(home, plan.experiment, scale, holdout)
    started = time.perf_counter()
    if options.dry_run:
        executor = DryRunExecutor(store_of(home), pool, log)
        executor.run(plan)
    else:
        folder.mkdir(parents=True, exist_ok=True)
        workspace = Workspace(pool=pool, store=store_of(home), log=log, progress=options.progress,
                              timings=folder / STAGE_TIMES,
                              scoring_pool=RememberingSimulator(pool))
        gpus = options.gpus_per_cell
        executor = (RayExecutor(workspace, gpus) if options.ray else
                    SubmititExecutor(workspace, options.slurm, gpus) if options.slurm else
                    ProcessExecutor(workspace, options.train_processes) if options.train_processes > 1 else
                    LocalExecutor(workspace))
        path = folder / RECORD
        rows = stored_rows(path)

        def on_record(record: CellRecord) -> None:
            rows[(record.cell, record.eval_setup, record.fold)] = record
            write_record(path, plan.experiment, scale, rows, holdout, log)

        executor.run(plan, on_record)
    verb = "would run" if options.dry_run else "run"
    by_kind = "".join(f"; {kind} {seconds:.0f} s" for kind, seconds in executor.seconds.items())
    log(f"{plan.experiment.name}: {len(executor.stages_run)} stages {verb}, the rest reused, "
        f"{time.perf_counter() - started:.0f} s{by_kind}")
    return folder, executor.stages_run
