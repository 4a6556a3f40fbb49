"""Stages as types and the executors that run them only through that
interface: a stage kind of a test's own runs under the local and dry-run
executors; a training stage's resources come from its scale; and the tiny
experiment through submitit (its local cluster: real subprocesses, the same
plan) gives the local record."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import pytest

from lfid.experiment import SCALES, experiment_from_dict, plan_experiment
from lfid.experiment.options import ExperimentOptions
from lfid.experiment.executors import DryRunExecutor, LocalExecutor
from lfid.experiment.resources import Resources
from lfid.experiment.stages import STAGE_KINDS, TRAIN, Stage, Workspace


@dataclass(frozen=True)
class CountingStage(Stage):
    """Writes its output once; counts its runs in a file beside it."""

    kind: ClassVar[str] = "count"

    def done(self, store: Path) -> bool:
        return self.output.exists()

    def run(self, ws: Workspace) -> None:
        runs = self.output.with_suffix(".runs")
        runs.write_text(str(int(runs.read_text() if runs.exists() else 0) + 1))
        self.output.write_text("done")

    def describe(self, store: Path, cost=None) -> str:
        return f"count into {self.output.name}"


def test_every_stage_kind_answers_the_interface():
    assert len(STAGE_KINDS) == 6
    for kind, cls in STAGE_KINDS.items():
        assert cls.kind == kind and issubclass(cls, Stage)
        for method in ("done", "run"):
            assert getattr(cls, method) is not getattr(Stage, method), (kind, method)


def test_the_executors_run_a_stage_kind_they_do_not_know(tmp_path):
    from types import SimpleNamespace

    from lfid.experiment.plan import CellPlan, Plan

    stage = CountingStage("counter", tmp_path / "out.txt")
    cell = CellPlan(SimpleNamespace(id="c"), "ball_within_template", 0, train="counter")
    plan = Plan(SimpleNamespace(name="t"), None, "test", {"counter": stage}, (cell,))
    lines = []
    dry = DryRunExecutor(tmp_path, pool=None, log=lines.append)
    dry.run(plan)  # it asks the stage whether it is done and what it is; it runs nothing
    assert dry.stages_run == [("count", "count into out.txt")] and not stage.done(tmp_path)
    executor = LocalExecutor(Workspace(pool=None, store=tmp_path, log=lines.append))
    executor.ensure(stage)
    executor.ensure(stage)
    assert executor.stages_run == [("count", "counter")]
    assert (tmp_path / "out.txt").read_text() == "done"
    assert (tmp_path / "out.runs").read_text() == "1"
    again = LocalExecutor(Workspace(pool=None, store=tmp_path, log=lines.append))
    again.ensure(stage)  # done in the store: another driver does not run it
    assert again.stages_run == [] and (tmp_path / "out.runs").read_text() == "1"
    done = DryRunExecutor(tmp_path, pool=None, log=lines.append)
    done.run(plan)
    assert done.stages_run == []


def test_a_training_stage_asks_what_its_scale_gives(tmp_path):
    from test_experiment import TINY, TINY_SCALE

    experiment = experiment_from_dict(TINY, "tiny.yaml")
    asked = Resources(gpus=3, cpus=12, memory_gb=40, hours=6)
    plan = plan_experiment(experiment, replace(TINY_SCALE, train_resources=asked), tmp_path,
                           tmp_path / "status")
    train = next(s for s in plan.stages.values() if s.kind == TRAIN)
    assert train.resources == asked
    job = train.job()
    assert job.resources == asked and job.args[2] == 3  # DDP over the three GPUs
    assert json.loads(json.dumps(job.args[0]))["model"] == "vit"  # plain data, for a pickle
    assert SCALES["paper"].train_resources.gpus == 1 and SCALES["cpu"].train_resources.gpus == 0
    others = [s for s in plan.stages.values() if s.kind != TRAIN]
    # They run next to the simulator.
    assert train.remote and others and all(not s.remote and s.job() is None for s in others)


@pytest.mark.parametrize("bad", [dict(gpus=-1), dict(cpus=0), dict(memory_gb=0),
                                 dict(hours="1"), dict(gpus=True)])
def test_bad_resources_are_one_sentence(bad):
    from lfid.errors import LfidError

    with pytest.raises(LfidError, match=r"^Resources: \w+ must be"):
        Resources(**bad)


def test_an_experiment_through_submitit_gives_the_local_record(pool, cache_dir, tmp_path):
    """The tiny experiment of test_experiment.py: its training cell as a job
    of submitit's local cluster (a subprocess with the stage's CPUs), the rest
    here, against a local run on as many threads."""
    pytest.importorskip("submitit", reason="the slurm extra is not installed: "
                                           "pip install 'lfid[slurm]'")
    from lfid.experiment import SlurmSettings, run_experiment
    from test_experiment import TINY, TINY_SCALE, record_essentials, tiny_record_here

    experiment = experiment_from_dict(TINY, "tiny.yaml")
    local = tiny_record_here(pool, cache_dir, tmp_path / "local")
    lines = []
    slurm = SlurmSettings(folder=tmp_path / "jobs", cluster="local")
    remote, stages = run_experiment(experiment, TINY_SCALE, tmp_path / "slurm", cache_dir, pool,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status-slurm",
                                                      slurm=slurm),
                                    log=lines.append)
    kinds = [kind for kind, _ in stages]
    assert kinds.count("train on Slurm") == 1 and "train" not in kinds
    assert any(line.startswith("  waiting for Slurm job ") for line in lines)
    assert list((tmp_path / "jobs").glob("*/*_result.pkl")), "no job ran through submitit"
    assert record_essentials(remote) == record_essentials(local)


def test_a_command_line_evaluation_is_the_experiments_own(pool, cache_dir, tmp_path, monkeypatch):
    """One front door: ``lfid evaluate`` names its folder as the runner names
    an evaluation, in the same store, so the experiment that needs it finds
    it done; the folder holds the command line's results."""
    import lfid.cli
    from lfid.experiment import run_experiment
    from lfid.experiment.stages import EVALUATE
    from test_experiment import TINY, TINY_SCALE

    experiment = experiment_from_dict({**TINY, "cells": TINY["cells"][:1]}, "tiny.yaml")
    plan = plan_experiment(experiment, TINY_SCALE, tmp_path, tmp_path / "status")
    stage = next(s for s in plan.stages.values() if s.kind == EVALUATE)
    monkeypatch.setenv("LFID_HOME", str(tmp_path))
    assert lfid.cli.main(["evaluate", "--scorer", "random", "--task-ids", ",".join(stage.tasks),
                          "--candidates", str(TINY_SCALE.candidates), "--workers", "1",
                          "--quiet"]) == 0
    found = list((tmp_path / "store" / "eval").glob("*/results.json"))
    assert [p.parent for p in found] == [stage.folder(tmp_path / "store")]
    _, stages = run_experiment(experiment, TINY_SCALE, tmp_path, cache_dir, pool,
                               ExperimentOptions(progress=False, status_root=tmp_path / "status"),
                               log=lambda _: None)
    assert stages == [], "the experiment evaluated again what the command line had"


def test_command_line_data_and_training_are_the_experiments_own(pool, cache_dir, tmp_path,
                                                               monkeypatch):
    """One front door: ``lfid data build`` and ``lfid train`` write where the
    runner's stages would, named the same way, so the experiment that needs
    them finds them done and only evaluates."""
    import lfid.cli
    from lfid.cli.options import DATA_FIELDS
    from lfid.experiment import run_experiment
    from lfid.experiment.executors import LocalExecutor
    from lfid.experiment.stages import DATA, STATUS_CACHE
    from test_experiment import TINY, TINY_SCALE

    experiment = experiment_from_dict({**TINY, "cells": TINY["cells"][1:]}, "tiny.yaml")
    plan = plan_experiment(experiment, TINY_SCALE, tmp_path, tmp_path / "status")
    runner = LocalExecutor(Workspace(pool=pool, store=tmp_path / "store", log=lambda _: None,
                                     progress=False))
    for stage in plan.stages.values():
        if stage.kind == STATUS_CACHE:
            runner.ensure(stage)
    monkeypatch.setenv("LFID_HOME", str(tmp_path))
    presets = {"train+dev": TINY_SCALE.image_data, "test": TINY_SCALE.image_data}
    for stage in (s for s in plan.stages.values() if s.kind == DATA):
        config = stage.config
        flags = [f"--{'actions' if name == 'num_actions' else name.replace('_', '-')}="
                 f"{getattr(config, name)}" for name in DATA_FIELDS]
        assert lfid.cli.main(["data", "build", "--data-preset", presets[config.split],
                              "--split", config.split, "--task-ids", ",".join(config.tasks),
                              "--status-cache", str(tmp_path / "status"), "--workers", "1",
                              "--quiet", *flags]) == 0
        assert (stage.output / "manifest.json").is_file(), stage.output
    train = next(s for s in plan.stages.values() if s.kind == TRAIN)
    config = train.config
    assert lfid.cli.main(["train", "--model", config.model, "--recipe", "cpu",
                          "--train-data", config.train_data, "--test-data", config.test_data,
                          "--max-steps", "4", "--batch-size", "8", "--epochs", "1",
                          "--log-every", "1", "--quiet"]) == 0
    assert (train.output / "summary.json").is_file(), sorted((tmp_path / "store" / "runs").iterdir())
    _, stages = run_experiment(experiment, TINY_SCALE, tmp_path, cache_dir, pool,
                               ExperimentOptions(progress=False, status_root=tmp_path / "status"),
                               log=lambda _: None)
    assert {kind for kind, _ in stages} == {"evaluate", "draw heat maps"}


def spend(path: str, seconds: float, fail: bool = False) -> str:
    """A job for the process executor's tests: sleeps, then appends its
    (start, end) to ``path``; or fails in one sentence."""
    import os
    import time

    from lfid.errors import LfidError

    if fail:
        raise LfidError(f"{Path(path).name} failed on purpose.")
    Path(f"{path}.pid").write_text(str(os.getpid()))
    started = time.time()
    time.sleep(seconds)
    with open(path, "w") as out:
        json.dump([started, time.time()], out)
    return Path(path).name


def test_the_process_executor_runs_jobs_side_by_side_longest_first(tmp_path):
    """Two processes: the heavy job and the light one start together (the
    heavy first), the one that waits for the light job starts after it ends,
    and the results come back in the jobs' order; a failing job's sentence
    reaches the caller."""
    from lfid.errors import LfidError
    from lfid.experiment.executors import ProcessExecutor
    from lfid.experiment.resources import Job

    def job(name, seconds, weight=1.0, fail=False):
        return Job(spend, (str(tmp_path / name), seconds, fail), Resources(), weight=weight)

    executor = ProcessExecutor(Workspace(pool=None, store=tmp_path, log=lambda _: None), 2)
    jobs = {"light": (job("light", 1.0), []), "after": (job("after", 0.1, weight=9), ["light"]),
            "heavy": (job("heavy", 2.0, weight=5), []),
            "last": (job("last", 0.1, weight=0.5), [])}
    assert executor.send(jobs) == ["light", "after", "heavy", "last"]
    spans = {name: json.loads((tmp_path / name).read_text()) for name in jobs}
    assert spans["heavy"][0] < spans["light"][1] and spans["light"][0] < spans["heavy"][1]
    assert spans["after"][0] >= spans["light"][1]
    # "last" was ready at once but the lightest: it waited for a free process
    # (whichever ended first: a worker spawned late under load starts late).
    assert spans["last"][0] >= min(spans["light"][1], spans["heavy"][1])
    failing = {"bad": (job("bad", 0, fail=True), []), "ok": (job("ok", 0.1), [])}
    with pytest.raises(LfidError, match="^bad failed on purpose"):
        executor.send(failing)
    with pytest.raises(LfidError, match="^The jobs orphan wait for jobs that are not"):
        executor.send({"orphan": (job("orphan", 0), ["gone"])})


def test_a_free_process_lends_its_cores_to_ready_stages_once_every_job_started(tmp_path):
    """While the last long job trains and a process has nothing left, the
    driver runs ready stages (``idle``) until none is, between its checks
    for finished jobs; not while a job still waits for another, whose start
    a stage would hold back."""
    from lfid.experiment.executors import ProcessExecutor
    from lfid.experiment.resources import Job

    def job(name, seconds, weight=1.0):
        return Job(spend, (str(tmp_path / name), seconds), Resources(), weight=weight)

    calls = []

    def idle():
        calls.append(time.time())
        return len(calls) <= 2  # two stages ran; then none is ready

    executor = ProcessExecutor(Workspace(pool=None, store=tmp_path, log=lambda _: None), 2)
    assert executor.send({"long": (job("long", 2.5, weight=5), []),
                          "short": (job("short", 0.2), [])}, idle=idle) == ["long", "short"]
    spans = {name: json.loads((tmp_path / name).read_text()) for name in ("long", "short")}
    assert len(calls) == 3 and spans["short"][1] <= calls[0] and calls[-1] < spans["long"][1]
    calls.clear()
    executor.send({"light": (job("light", 0.2), []), "heavy": (job("heavy", 1.5, weight=5), []),
                   "after": (job("after", 1.0), ["heavy"])}, idle=idle)
    heavy = json.loads((tmp_path / "heavy").read_text())
    assert calls and min(calls) >= heavy[1]  # light's process idled while "after" waited


def test_the_ready_stages_stop_at_a_cell_still_training(pool, cache_dir, tmp_path):
    """What a free process lends its cores to: the stages of the cells that
    need no job (RAND's evaluation) and the local ones before a job (the
    LfI cell's datasets); never a training, nor what needs its run."""
    from lfid.experiment.executors import ProcessExecutor
    from lfid.experiment.stages import EVALUATE, store_of
    from test_experiment import TINY, TINY_SCALE

    plan = plan_experiment(experiment_from_dict(TINY, "tiny.yaml"), TINY_SCALE, tmp_path,
                           tmp_path / "status")
    executor = ProcessExecutor(Workspace(pool=pool, store=store_of(tmp_path),
                                         log=lambda _: None, progress=False), 2)
    while executor.run_a_ready_stage(plan):
        pass
    kinds = [kind for kind, _ in executor.stages_run]
    assert TRAIN not in kinds and "build data" in kinds
    evaluated = [name for kind, name in executor.stages_run if kind == EVALUATE]
    assert len(evaluated) == 1 and evaluated[0].startswith("random")
    assert not executor.run_a_ready_stage(plan)


@pytest.mark.parametrize("bad", [0, -1, True, "2", 65])
def test_bad_train_processes_are_one_sentence(bad):
    from lfid.errors import LfidError

    with pytest.raises(LfidError, match="^Experiment options: train_processes"):
        ExperimentOptions(train_processes=bad)


def test_train_processes_and_a_cluster_exclude_each_other():
    from lfid.errors import LfidError

    with pytest.raises(LfidError, match="^train_processes trains side by side"):
        ExperimentOptions(train_processes=2, ray=True)


def test_an_experiment_trained_side_by_side_gives_the_local_record(pool, cache_dir, tmp_path):
    """The tiny experiment with two seeds of its LfI cell, trained in two
    processes on half the cores each, against a local run on as many
    threads: the same record, each training in a process of its own."""
    import torch

    from lfid.experiment import RECORD, run_experiment
    from lfid.experiment.executors import ProcessExecutor
    from lfid.sim.pool import usable_cores
    from test_experiment import TINY, record_essentials
    from test_experiment import TINY_SCALE

    two_seeds = {**TINY, "cells": [TINY["cells"][0], {**TINY["cells"][1], "seeds": [0, 1]}]}
    experiment = experiment_from_dict(two_seeds, "tiny.yaml")
    lines = []
    side, stages = run_experiment(experiment, TINY_SCALE, tmp_path / "side", cache_dir, pool,
                                  ExperimentOptions(progress=False, train_processes=2,
                                                    status_root=tmp_path / "status"),
                                  log=lines.append)
    kinds = [kind for kind, _ in stages]
    assert kinds.count("train on processes") == 2 and "train" not in kinds
    assert sum(line.startswith("  done in a process") for line in lines) == 2
    timed = [json.loads(line) for line in (side / "stages.jsonl").read_text().splitlines()]
    assert sum(t["kind"] == TRAIN for t in timed) == 2
    half = max(1, usable_cores() // 2)
    for row in json.loads((side / RECORD).read_text())["records"]:
        if row.get("run"):  # each trained on its share of the cores
            assert json.loads((Path(row["run"]) / "summary.json").read_text())["threads"] == half
    threads = torch.get_num_threads()
    torch.set_num_threads(half)
    try:
        here, _ = run_experiment(experiment, TINY_SCALE, tmp_path / "here", cache_dir, pool,
                                 ExperimentOptions(progress=False, status_root=tmp_path / "status"),
                                 log=lambda _: None)
    finally:
        torch.set_num_threads(threads)
    assert record_essentials(side) == record_essentials(here)
    assert ProcessExecutor(Workspace(pool=None, store=tmp_path), 2, cores=8).threads == 4


def test_a_killed_drivers_workers_stop(tmp_path):
    """A driver killed outright (SIGKILL: no handler runs) leaves no worker
    training on: each worker gets SIGTERM from the kernel when its driver dies."""
    import os
    import signal
    import subprocess
    import sys
    import time

    started = tmp_path / "started"
    driver = subprocess.Popen([sys.executable, "-c", f"""
import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_executors import spend, Resources, Workspace
from lfid.experiment.executors import ProcessExecutor
from lfid.experiment.resources import Job
executor = ProcessExecutor(Workspace(pool=None, store={str(tmp_path)!r}, log=print), 1)
executor.send({{"long": (Job(spend, ({str(started)!r}, 120.0), Resources()), [])}})
"""])
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "started.pid").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        worker = int((tmp_path / "started.pid").read_text())
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(10)
        deadline = time.monotonic() + 10
        while Path(f"/proc/{worker}").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        state = Path(f"/proc/{worker}/stat")
        assert not state.exists() or state.read_text().rsplit(")", 1)[1].split()[0] == "Z", \
            "the worker outlived its driver"
    finally:
        driver.kill()
