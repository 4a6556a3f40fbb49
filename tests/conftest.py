"""Shared fixtures: the real simulator (a session-wide pool) and an oracle that
runs plain phyre calls in the simulator venv."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lfid.paths import default_cache_dir, default_sim_venv
from lfid.sim.environment import load_record, venv_python
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, standard_actions

ORACLE = Path(__file__).with_name("phyre_direct.py")
# One test task from each of several templates, easy to hard.
SAMPLE_TEMPLATES = ("00000", "00004", "00009", "00013", "00017", "00022")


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
