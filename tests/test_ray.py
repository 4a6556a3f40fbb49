"""The Ray backend on a real Ray started here (``ray.init(num_cpus=2)``):
the same answers as the local pool, recovery from a killed actor, the
command line's --ray, and a whole experiment through Ray.

Skipped, with the reason, where the ``ray`` extra is not installed."""

from __future__ import annotations

from lfid.experiment.options import ExperimentOptions

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed: pip install 'lfid[ray]'")

from disrupted_build import build_with_a_disruption  # noqa: E402
from lfid.data.cache import StatusCache  # noqa: E402
from lfid.errors import LfidError, SimulatorError  # noqa: E402
from lfid.sim.ray_pool import RaySimulatorPool, require_ray  # noqa: E402
from lfid.tasks import standard_actions  # noqa: E402


@pytest.fixture(scope="module")
def local_ray(sim_venv):
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"LFID_SIM_VENV": str(sim_venv)}})
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


@pytest.fixture(scope="module")
def ray_pool(local_ray, sim_venv, cache_dir):
    with RaySimulatorPool(venv=sim_venv) as backend:
        yield backend


def test_the_same_answers_as_the_local_pool(ray_pool, pool, sample_pairs):
    task_ids, actions = sample_pairs
    assert ray_pool.num_workers == 2
    np.testing.assert_array_equal(ray_pool.statuses(task_ids, actions),
                                  pool.statuses(task_ids, actions))
    for resolution in (None, 64):
        ours, local = (p.first_frames(task_ids, actions, resolution=resolution)
                       for p in (ray_pool, pool))
        np.testing.assert_array_equal(ours.valid, local.valid)
        np.testing.assert_array_equal(ours.frames, local.frames)
    ours, local = (p.rollouts(task_ids[:60], actions[:60], max_frames=3, resolution=64)
                   for p in (ray_pool, pool))
    np.testing.assert_array_equal(ours.statuses, local.statuses)
    assert len(ours.frames) == 60
    assert all(np.array_equal(a, b) for a, b in zip(ours.frames, local.frames))
    unique = sorted(set(task_ids))
    np.testing.assert_array_equal(ray_pool.initial_scenes(unique), pool.initial_scenes(unique))
    assert ray_pool.versions()["phyre"] == "0.2.2"
    with pytest.raises(SimulatorError, match="Unknown task id"):
        ray_pool.statuses(["99999:000"], standard_actions(1))


def test_a_killed_actor_loses_nothing(ray_pool, pool, fold0, tmp_path):
    """ray.kill of an actor while a status cache builds: its chunks go to the
    others, and the cache ends with the bytes of a local build."""
    tasks = list(fold0.train[:8])
    build_with_a_disruption(tasks, ray_pool, pool, tmp_path,
                            lambda: ray.kill(ray_pool.actors()[0]))
    # The pool carries on with a replacement actor.
    np.testing.assert_array_equal(ray_pool.statuses(tasks[:1], standard_actions(1)),
                                  pool.statuses(tasks[:1], standard_actions(1)))


def test_a_node_without_the_simulator_is_named_with_the_fix(ray_pool, tmp_path, cache_dir):
    ray_pool.release()  # a CPU for the new pool's actor (the next call restarts these)
    with pytest.raises(SimulatorError, match=r"Ray node .* cannot simulate.*lfid setup"):
        RaySimulatorPool(num_actors=1, venv=tmp_path / "no-venv")


def test_cache_build_on_ray_from_the_command_line(ray_pool, sim_venv, cache_dir, fold0, pool,
                                                  tmp_path, local_ray):
    ray_pool.release()  # the command's own pool takes the CPUs
    tasks = list(fold0.test[:3])
    env = dict(os.environ, LFID_SIM_VENV=str(sim_venv), LFID_HOME=str(cache_dir.parent))
    done = subprocess.run([sys.executable, "-m", "lfid.cli", "cache", "build", "--task-ids",
                           ",".join(tasks), "--actions", "300", "--quiet", "--ray", local_ray,
                           "--out", str(tmp_path)], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    cache = StatusCache(tmp_path, 300)
    expected = np.stack([pool.statuses([t] * 300, standard_actions(300)) for t in tasks])
    np.testing.assert_array_equal(cache.matrix(tasks), expected)


def test_without_ray_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(LfidError, match=r"pip install 'lfid\[ray\]'"):
        require_ray()


def test_an_experiment_through_ray_gives_the_local_record(ray_pool, pool, cache_dir, tmp_path):
    """The tiny experiment of test_experiment.py: its simulation stages on the
    Ray pool and its training cells as Ray tasks, against a local run."""
    from lfid.experiment import experiment_from_dict, run_experiment
    from test_experiment import TINY, TINY_SCALE, record_essentials, tiny_record_here

    experiment = experiment_from_dict(TINY, "tiny.yaml")
    local = tiny_record_here(pool, cache_dir, tmp_path / "local")
    remote, stages = run_experiment(experiment, TINY_SCALE, tmp_path / "ray", cache_dir, ray_pool,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status-ray",
                                                      ray=True),
                                    log=lambda _: None)
    assert [s for s, _ in stages].count("train on Ray") == 1
    assert "train" not in [s for s, _ in stages]
    assert record_essentials(remote) == record_essentials(local)


# Slow (25 s): opt-in with `make test-slow`; the quick suite keeps Ray's retried simulations
# (test_a_killed_actor_loses_nothing) and resumed training (tests/test_many_drivers.py).
@pytest.mark.slow
def test_a_training_task_whose_worker_dies_is_retried_and_resumes(local_ray, ray_pool, tiny_data,
                                                                  tmp_path):
    """SIGKILL of the Ray worker that trains a run (what a dying node does to
    it): Ray retries the task, whose training resumes from the run's last
    checkpoint, and every step is logged once."""
    import time

    from lfid.experiment.executors import ray_job_task
    from lfid.experiment.resources import Job, Resources
    from lfid.train_job import train_job
    from lfid.locks import lock_path
    from lfid.train import TrainConfig

    ray_pool.release()  # the task takes a CPU
    run = tmp_path / "run"
    steps = 300  # the kill lands at step 60, long before the end
    config = TrainConfig(train_data=str(tiny_data["train"]), model="vit", max_steps=steps,
                         batch_size=8, log_every=1, checkpoint_every=20)
    job = Job(train_job, (json.loads(json.dumps(config.__dict__)), str(run), 1), Resources())
    ref = ray_job_task(ray, job.resources).remote(job)
    metrics = run / "metrics.jsonl"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and not (metrics.exists()
                                               and metrics.read_text().count("\n") >= 60):
        time.sleep(0.1)
    owner = json.loads(lock_path(run).with_suffix(".owner").read_text())
    os.kill(owner["pid"], 9)  # the training worker: its claim on the run is dropped with it
    before = metrics.read_text().splitlines()
    assert len(before) < steps, "the task ended before it could be killed"
    summary = ray.get(ref, timeout=600)
    assert not summary["interrupted"] and summary["steps"] == steps
    rows = [json.loads(line) for line in metrics.read_text().splitlines()]
    assert [r["step"] for r in rows if r["split"] == "train"] == list(range(1, steps + 1))
    # Rows up to a checkpoint surely written before the kill are the first attempt's own.
    kept = [line for line in before if json.loads(line)["step"] <= 20 * (len(before) // 20) - 20]
    assert metrics.read_text().splitlines()[:len(kept)] == kept, "the retry trained from zero"
