"""The status cache: content, resume after a kill, shards, phyre's own cache file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lfid.data.cache import StatusCache, build_status_cache, official_cache_folder
from lfid.errors import LfidError
from lfid.tasks import standard_actions

LFID = [sys.executable, "-m", "lfid.cli"]


@pytest.fixture(scope="module")
def cache_tasks(fold0):
    return sorted(next(t for t in fold0.train if t.startswith(p)) for p in ("00000", "00007", "00019"))


def _files(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("tasks/*")) if p.is_file()}


def test_statuses_equal_direct_simulation(pool, phyre_direct, tmp_path, cache_tasks):
    cache = StatusCache(tmp_path, 300, create=True)
    record = build_status_cache(cache, cache_tasks, pool, progress=False, use_official=False)
    assert record["built"] == cache_tasks and cache.task_ids() == cache_tasks
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, 3, 60), rng.integers(0, 300, 60)
    actions = standard_actions(300)
    truth = phyre_direct(task_ids=[cache_tasks[r] for r in rows], actions=actions[cols].tolist())
    np.testing.assert_array_equal(cache.matrix(cache_tasks)[rows, cols], truth["statuses"])
    # A second build has nothing left to do.
    assert build_status_cache(cache, cache_tasks, pool, progress=False)["built"] == []


def test_shards_write_the_same_content_as_one_build(pool, tmp_path, cache_tasks):
    whole = StatusCache(tmp_path / "whole", 200, create=True)
    build_status_cache(whole, cache_tasks, pool, progress=False)
    parts = StatusCache(tmp_path / "parts", 200, create=True)
    built = [build_status_cache(parts, cache_tasks, pool, shard=(i, 2), progress=False)["built"]
             for i in range(2)]
    assert not set(built[0]) & set(built[1])
    assert _files(tmp_path / "parts") == _files(tmp_path / "whole")


def test_a_killed_build_resumes_to_identical_bytes(sim_venv, pool, cache_dir, tmp_path, fold0):
    # 6 tasks of 1,500 actions: the build simulates 5 tasks per call
    # (PAIRS_PER_CALL), so the kill lands before the sixth.
    tasks = ",".join(fold0.train[:6])
    command = LFID + ["cache", "build", "--task-ids", tasks, "--actions", "1500", "--quiet",
                      "--workers", "2", "--no-official"]
    env = dict(os.environ, LFID_SIM_VENV=str(sim_venv))
    victim = subprocess.Popen(command + ["--out", str(tmp_path / "killed")], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    tasks_dir = tmp_path / "killed" / "actions-1500" / "tasks"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(tasks_dir.glob("0*.npy"))) < 2:
        time.sleep(0.05)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    done_before = len(list(tasks_dir.glob("0*.npy")))
    assert 2 <= done_before < 6, "the build was killed part-way"
    # What a writer killed between its temporary file and the rename leaves
    # (the kill above lands there only by chance, so one is planted too).
    undone = next(t for t in fold0.train[:6] if not (tasks_dir / f"{t.replace(':', '-')}.npy").exists())
    (tasks_dir / f".{undone.replace(':', '-')}.99999.tmp").write_bytes(b"\x93NUMPY partial")
    subprocess.run(command + ["--out", str(tmp_path / "killed")], env=env, check=True,
                   capture_output=True)
    # The uninterrupted build, in this process (the same code, without a start-up).
    build_status_cache(StatusCache(tmp_path / "clean", 1500, create=True), fold0.train[:6], pool,
                       progress=False, use_official=False)
    resumed, clean = _files(tmp_path / "killed"), _files(tmp_path / "clean")
    assert len(clean) == 6 and resumed == clean


def test_phyre_official_cache_is_used_and_checked(pool, phyre_direct, tmp_path, monkeypatch,
                                                  cache_tasks):
    monkeypatch.setenv("PHYRE_CACHE_DIR", str(tmp_path / "phyre"))
    folder = official_cache_folder()
    folder.mkdir(parents=True)
    phyre_direct(official_cache={"folder": str(folder), "task_ids": cache_tasks, "count": 250})
    from_official = StatusCache(tmp_path / "a", 250, create=True)
    record = build_status_cache(from_official, cache_tasks, pool, progress=False, verify_sample=50)
    assert record["source"].startswith("phyre's cache")
    simulated = StatusCache(tmp_path / "b", 250, create=True)
    build_status_cache(simulated, cache_tasks, pool, progress=False, use_official=False)
    np.testing.assert_array_equal(from_official.matrix(cache_tasks), simulated.matrix(cache_tasks))

    phyre_direct(official_cache={"folder": str(folder), "task_ids": cache_tasks, "count": 250,
                                 "corrupt": True})
    with pytest.raises(LfidError, match="disagree with the simulator"):
        build_status_cache(StatusCache(tmp_path / "c", 250, create=True), cache_tasks, pool,
                           progress=False, verify_sample=50)


def test_cache_errors_are_clear(tmp_path, cache_tasks):
    with pytest.raises(LfidError, match="lfid cache build --actions 10"):
        StatusCache(tmp_path, 10)
    cache = StatusCache(tmp_path, 10, create=True)
    with pytest.raises(LfidError, match="not in the status cache"):
        cache.statuses(cache_tasks[0])
    (cache.tasks_dir / (cache_tasks[0].replace(":", "-") + ".npy")).write_bytes(b"garbage")
    with pytest.raises(LfidError, match="unreadable"):
        cache.statuses(cache_tasks[0])
    manifest = cache.folder / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"action_sha256": "', '"action_sha256": "0'))
    with pytest.raises(LfidError, match="another action_sha256"):
        StatusCache(tmp_path, 10)


class CountingPool:
    """The real pool, counting the status simulations asked of it."""

    def __init__(self, pool):
        self.pool, self.simulated = pool, 0

    def statuses(self, task_ids, actions):
        self.simulated += len(task_ids)
        return self.pool.statuses(task_ids, actions)

    def __getattr__(self, name):
        return getattr(self.pool, name)


def test_a_smaller_cache_takes_the_prefix_of_a_larger_one(pool, tmp_path, cache_tasks):
    """No action is simulated twice: the first 100 statuses of a 300-action
    cache are the 100-action cache (the standard list's prefix property)."""
    tasks = cache_tasks[:2]
    build_status_cache(StatusCache(tmp_path, 300, create=True), tasks, pool, progress=False,
                       use_official=False)
    counting = CountingPool(pool)
    small = StatusCache(tmp_path, 100, create=True)
    record = build_status_cache(small, tasks + cache_tasks[2:3], counting, progress=False,
                                use_official=False)
    assert counting.simulated == 100  # only the task the larger cache lacks
    assert record["simulated"] == [cache_tasks[2]]
    assert "2 tasks from the prefix of actions-300" in record["source"]
    for task in tasks + cache_tasks[2:3]:
        np.testing.assert_array_equal(small.statuses(task),
                                      pool.statuses([task] * 100, standard_actions(100)))


def test_a_build_that_will_not_fit_stops_before_it_starts(pool, cache_dir, tmp_path, cache_tasks,
                                                          monkeypatch):
    import shutil
    from collections import namedtuple

    from lfid.data.build import DataConfig, build_dataset

    cache = StatusCache(tmp_path / "status", 200, create=True)
    build_status_cache(cache, cache_tasks[:2], pool, progress=False, use_official=False)
    Usage = namedtuple("Usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10 ** 9, 10 ** 9 - 100, 100))
    with pytest.raises(LfidError, match=r"1 missing task of its sample store\) needs .* GiB "
                                        r"\(.* bytes\) in .*data/samples/\S+ but only 0.00 GiB "
                                        r"\(100 bytes\) are free"):
        build_dataset(DataConfig(split="train+dev", tasks=tuple(cache_tasks[:2]), num_actions=200),
                      tmp_path / "data", cache, pool, progress=False)
    assert not list((tmp_path / "data").glob("samples/*/*/meta.json"))  # nothing was built
    with pytest.raises(LfidError, match="The status cache of 1 tasks x 200 actions needs"):
        build_status_cache(cache, cache_tasks[2:3], pool, progress=False)


# lfid's shipped statuses (lfid.data.shipped): the cpu scale's train + dev tasks.

def test_the_shipped_statuses_are_the_cpu_scales_tasks_as_the_simulator_gives_them(pool):
    from lfid.data.cache import verify_statuses
    from lfid.data.shipped import SHIPPED_SELECTIONS, load_shipped
    from lfid.experiment.spec import SCALES, fold_tasks

    shipped = load_shipped()
    expected = set()
    for eval_setup, fold in SHIPPED_SELECTIONS:
        expected |= set(fold_tasks(SCALES["cpu"], eval_setup, fold, "test")[0])
    assert shipped.task_ids == tuple(sorted(expected)) and shipped.num_actions == 1000
    assert ("ball_within_template", 0) in SHIPPED_SELECTIONS  # the demo's
    assert shipped.phyre == pool.versions()["phyre"]
    # 300 (task, action) pairs drawn over all 321 tasks, simulated again.
    verify_statuses(pool, list(shipped.task_ids), standard_actions(1000), shipped.statuses, 300,
            "the shipped statuses", "ship them again")


def test_a_build_takes_shipped_statuses_once_a_sample_agrees(pool, tmp_path, cache_tasks):
    counting = CountingPool(pool)
    shipped_cache = StatusCache(tmp_path / "a", 300, create=True)
    record = build_status_cache(shipped_cache, cache_tasks, counting, progress=False,
                                use_official=False, use_shipped=True, verify_sample=40)
    assert counting.simulated == 40 and record["simulated"] == []
    assert "3 tasks from lfid's shipped statuses, 40 verified" in record["source"]
    simulated = StatusCache(tmp_path / "b", 300, create=True)
    assert build_status_cache(simulated, cache_tasks, pool, progress=False,
                              use_official=False)["simulated"] == cache_tasks  # off by default
    np.testing.assert_array_equal(shipped_cache.matrix(cache_tasks), simulated.matrix(cache_tasks))
    # Fewer statuses than the sample: each is checked, none twice over.
    small, counting.simulated = StatusCache(tmp_path / "c", 50, create=True), 0
    record = build_status_cache(small, cache_tasks[:1], counting, progress=False,
                                use_official=False, use_shipped=True)
    assert counting.simulated == 50 and "1 tasks from lfid's shipped statuses, 50 verified" \
        in record["source"]


def test_shipped_statuses_that_disagree_with_the_simulator_are_refused(pool, tmp_path,
                                                                      cache_tasks):
    from lfid.data.shipped import load_shipped, write_shipped

    truth = StatusCache(tmp_path / "truth", 1000, create=True)
    build_status_cache(truth, cache_tasks, pool, progress=False, use_official=False)
    wrong = -truth.matrix(cache_tasks)  # solved <-> unsolved, invalid stays invalid
    sha = write_shipped(tmp_path / "wrong.npz", cache_tasks, wrong, "0.2.2")
    shipped = load_shipped(tmp_path / "wrong.npz", sha)
    cache = StatusCache(tmp_path / "c", 1000, create=True)
    with pytest.raises(LfidError, match=r"Of 100 sampled statuses of lfid's shipped statuses, "
                                        r"\d+ disagree with the simulator"):
        build_status_cache(cache, cache_tasks, pool, progress=False, use_official=False,
                           use_shipped=True, shipped=shipped, verify_sample=100)
    assert cache.task_ids() == []  # nothing written


def test_a_shipped_file_is_read_only_where_it_is_the_pinned_one(tmp_path, cache_tasks):
    import io
    import shutil

    from lfid.data.shipped import SHIPPED_FILE, load_shipped
    from lfid.files import sha256_file

    assert load_shipped(tmp_path / "absent.npz") is None
    copy = tmp_path / "copy.npz"
    shutil.copy(SHIPPED_FILE, copy)
    with open(copy, "ab") as stream:
        stream.write(b"\0")
    with pytest.raises(LfidError, match="not the file this lfid pinned"):
        load_shipped(copy)

    def saved(name, **arrays):  # a file whose SHA-256 is pinned: its arrays are checked
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        (tmp_path / name).write_bytes(buffer.getvalue())
        return load_shipped(tmp_path / name, sha256_file(tmp_path / name))

    good = dict(task_ids=np.asarray(cache_tasks), statuses=np.zeros((3, 10), np.int8),
                actions_sha256=np.asarray("0"), phyre=np.asarray("0.2.2"))
    with pytest.raises(LfidError, match="made with another action list"):
        saved("a.npz", **good)
    with pytest.raises(LfidError, match="unreadable"):
        saved("b.npz", **dict(good, task_ids=np.asarray(cache_tasks, object)))
    with pytest.raises(LfidError, match="not -1, 0 or 1"):
        saved("c.npz", **dict(good, statuses=np.full((3, 10), 7, np.int8)))
    with pytest.raises(LfidError, match="not one of the ball tier's"):
        saved("d.npz", **dict(good, task_ids=np.asarray(["00100:000"] + cache_tasks[1:])))
    with pytest.raises(LfidError, match=r"int64 \(3, 10\)"):
        saved("e.npz", **dict(good, statuses=np.zeros((3, 10), np.int64)))
    with pytest.raises(LfidError, match="unreadable"):
        saved("f.npz", **dict(good, extra=np.zeros(1)))


def test_an_experiments_status_cache_stage_takes_the_shipped_statuses(pool, tmp_path,
                                                                      cache_tasks):
    from lfid.data.build import DataConfig
    from lfid.data.cache import cache_folder
    from lfid.experiment.stages import StatusCacheStage, Workspace

    config = DataConfig(split="train+dev", tasks=tuple(cache_tasks), num_actions=300)
    stage = StatusCacheStage("statuses", cache_folder(tmp_path, 300), config=config,
                             tasks=tuple(cache_tasks), options={"status_root": str(tmp_path)})
    counting = CountingPool(pool)
    stage.run(Workspace(pool=counting, store=tmp_path / "store", progress=False))
    assert stage.done(tmp_path / "store")
    assert counting.simulated == 200  # the default sample checked, no task simulated


def test_the_shipping_tool_refuses_statuses_a_cache_copied(pool, tmp_path, cache_tasks):
    """tools/ship_statuses.py writes the file only from simulated statuses:
    a cache that took them from the shipped file would ship copies of copies."""
    root = tmp_path / "status"
    build_status_cache(StatusCache(root, 1000, create=True), cache_tasks, pool, progress=False,
                       use_official=False, use_shipped=True, verify_sample=10)
    out = tmp_path / "out.npz"
    done = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "tools" /
                                               "ship_statuses.py"),
                           "--cache", str(root), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 2 and not out.exists()
    assert done.stderr.strip().splitlines()[-1] == (
        f"ship_statuses.py: error: 3 of the tasks in {root / 'actions-1000'} (first: "
        f"{cache_tasks[0]}) were copied there, not simulated; give --cache an empty folder.")


def test_a_plan_costs_a_shipped_task_at_the_check_alone(tmp_path, cache_tasks):
    from lfid.data.build import DataConfig
    from lfid.data.cache import VERIFY_SAMPLE, cache_folder
    from lfid.data.shipped import load_shipped
    from lfid.experiment.costs import CostModel
    from lfid.experiment.stages import StatusCacheStage

    from lfid.phyre_b import ball_task_ids

    unshipped = next(t for t in ball_task_ids() if t not in load_shipped().task_ids)

    def simulations(tasks, actions):
        config = DataConfig(split="train+dev", tasks=tuple(tasks), num_actions=actions)
        stage = StatusCacheStage("statuses", cache_folder(tmp_path, actions), config=config,
                                 tasks=tuple(tasks), options={"status_root": str(tmp_path)})
        return CostModel(tmp_path / "store").cost(stage).simulations

    assert simulations(cache_tasks, 300) == VERIFY_SAMPLE
    assert simulations([unshipped], 300) == 300
    assert simulations(cache_tasks + [unshipped], 1000) == VERIFY_SAMPLE + 1000
    assert simulations(cache_tasks, 1001) == 3 * 1001  # the file holds 1,000 actions a task
