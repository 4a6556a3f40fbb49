"""Shared fixtures: the real simulator (a session-wide pool) and an oracle that
runs plain phyre calls in the simulator venv."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from lfid.paths import default_cache_dir, default_sim_venv
from lfid.sim.environment import load_record, venv_python
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, standard_actions

ORACLE = Path(__file__).with_name("phyre_direct.py")
# Every process a test starts inherits this variable, set to the test's own
# mark, so that one left behind is found even once its parent is gone (an
# orphan is re-parented away from the test, but keeps its environment).
MARK = "LFID_TEST_PROCESS_MARK"
# How long a test's processes may take to exit after it ends.
LEFTOVER_GRACE_S = 15.0
# One test task from each of several templates, easy to hard.
SAMPLE_TEMPLATES = ("00000", "00004", "00009", "00013", "00017", "00022")


def pytest_configure(config):
    """Under pytest-xdist (``make test`` runs two workers), each worker and
    every process its tests start get one thread: two workers with two torch
    threads each would oversubscribe CI's 2 cores."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OMP_NUM_THREADS"] = "1"
        import torch

        torch.set_num_threads(1)


# The command line of the process that a spawned multiprocessing pool starts
# once per interpreter (the process executor's); it outlives the pool.
RESOURCE_TRACKER = "from multiprocessing.resource_tracker import main"


def marked_processes(mark: str) -> dict:
    """pid -> command line of every live process whose environment holds ``mark``."""
    found, needle = {}, f"{MARK}={mark}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            status = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            if status == "Z":  # a zombie has ended; only its parent's wait is missing
                continue
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            if RESOURCE_TRACKER in command:
                continue  # multiprocessing's own helper: one per interpreter, ends with it
            found[int(entry.name)] = command
        except OSError:  # it ended while we looked
            continue
    return found


@pytest.fixture(autouse=True)
def no_process_outlives_its_test(request):
    """Fail a test that leaves a process behind (and kill what it left), so
    that a test which catches a hang never leaves the hang running."""
    mark = f"{os.getpid()}-{request.node.nodeid}"
    os.environ[MARK] = mark
    try:
        yield
    finally:
        del os.environ[MARK]
    deadline = time.monotonic() + LEFTOVER_GRACE_S
    left = marked_processes(mark)
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = marked_processes(mark)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if left:
        pytest.fail(f"{len(left)} process(es) started by this test outlived it (killed now): "
                    + "; ".join(f"{pid}: {cmd[:160]}" for pid, cmd in left.items()))


@pytest.fixture(scope="session")
def sim_venv() -> Path:
    venv = default_sim_venv()
    if load_record(venv) is None:
        pytest.fail(f"no simulator environment at {venv}: run `make setup` (or `lfid setup`)")
    return venv


@pytest.fixture(scope="session")
def cache_dir() -> Path:
    return default_cache_dir()


@pytest.fixture(scope="session")
def pool(sim_venv, cache_dir):
    with SimulatorPool(num_workers=2, venv=sim_venv) as shared:
        # Start both workers now, outside any test: they live as long as the
        # session (no_process_outlives_its_test would count them as one test's).
        shared.statuses(["00000:000"] * 512, standard_actions(512))
        assert len(shared.worker_pids()) == 2
        yield shared


@pytest.fixture(scope="session")
def fold0(pool, cache_dir):
    return get_fold("ball_within_template", 0)


@pytest.fixture(scope="session")
def phyre_direct(sim_venv, tmp_path_factory):
    """Run plain phyre in the simulator venv: phyre_direct(**request) -> dict of arrays."""

    def run(**request):
        out = tmp_path_factory.mktemp("oracle") / "out.npz"
        request["out"] = str(out)
        subprocess.run([str(venv_python(sim_venv)), str(ORACLE)], input=json.dumps(request),
                       text=True, check=True, timeout=600)
        with np.load(out) as data:
            return {key: data[key] for key in data.files}

    return run


@pytest.fixture(scope="session")
def sample_pairs(pool, fold0):
    """(task_ids, actions): 30 standard actions on one test task of each sample
    template, up to two solving actions per task from the first 400, two actions
    whose ball leaves the scene; shuffled so that tasks interleave."""
    tasks = [next(t for t in fold0.test if t.startswith(template)) for template in SAMPLE_TEMPLATES]
    actions = standard_actions(30)
    task_ids = [t for t in tasks for _ in range(len(actions))]
    pairs = [np.tile(actions, (len(tasks), 1))]
    candidates = standard_actions(400)
    for task in tasks:  # the oracle checks these statuses like all others
        solving = np.flatnonzero(pool.statuses([task] * len(candidates), candidates) == 1)[:2]
        task_ids += [task] * len(solving)
        pairs.append(candidates[solving])
    pairs.append(np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 0.9]], np.float32))
    task_ids += [tasks[0], tasks[1]]
    pair_actions = np.concatenate(pairs)
    order = np.random.RandomState(0).permutation(len(task_ids))
    return [task_ids[i] for i in order], pair_actions[order]


@pytest.fixture(scope="session")
def sample_truth(sample_pairs, phyre_direct):
    task_ids, actions = sample_pairs
    return phyre_direct(task_ids=task_ids, actions=actions.tolist(), stride=60)


@pytest.fixture(scope="session")
def tiny_data(pool, fold0, cache_dir, tmp_path_factory):
    """Train and dev datasets at CPU scale (64 px, 4 frames) from a few real
    tasks: {"train": folder, "dev": folder, "tasks": (...)}."""
    from lfid.data.build import DataConfig, build_dataset
    from lfid.data.cache import StatusCache, build_status_cache

    root = tmp_path_factory.mktemp("tiny-data")
    train_tasks = tuple(sorted(next(t for t in fold0.train if t.startswith(p))
                               for p in ("00000", "00001", "00002", "00012")))
    dev_tasks = tuple(sorted(next(t for t in fold0.dev if t.startswith(p))
                             for p in ("00000", "00002")))
    cache = StatusCache(root / "status", 300, create=True)
    build_status_cache(cache, train_tasks + dev_tasks, pool, progress=False)
    folders = {}
    for split, tasks in (("train", train_tasks), ("dev", dev_tasks)):
        config = DataConfig(split=split, tasks=tasks, num_actions=300, positives=8, negatives=8,
                            resolution=64, frames=4)
        build_dataset(config, root / split, cache, pool, progress=False)
        folders[split] = root / split
    return {**folders, "tasks": train_tasks}
