"""Real SIGKILLs of a data build and of an evaluation (not imitated by
deleting files), and `lfid evaluate` / `lfid merge` / argument errors /
Ctrl-C from the command line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lfid.data.cache import StatusCache, build_status_cache
from lfid.locks import LOCKS

LFID = [sys.executable, "-m", "lfid.cli"]


def _env(sim_venv, home):
    return dict(os.environ, LFID_SIM_VENV=str(sim_venv), LFID_HOME=str(home))


def _wait_for(condition, seconds=120):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not condition():
        time.sleep(0.02)
    return condition()


def _tree(root: Path) -> dict:
    """Every stored file under ``root`` (the builders' locks are not data)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and LOCKS not in p.parts}


@pytest.fixture(scope="module")
def eval_home(tmp_path_factory):
    """An empty home of the subprocesses' own: the fold lists ship with the
    package, so nothing from the developer's home may be needed (CI starts from
    a clean clone, where ``.lfid/cache`` does not exist)."""
    return tmp_path_factory.mktemp("home")


def test_a_killed_data_build_resumes_to_identical_bytes(pool, sim_venv, cache_dir, fold0,
                                                        tmp_path, eval_home):
    tasks = [t for t in fold0.train if t.startswith(("00000", "00001"))][:8]
    status = tmp_path / "status"
    build_status_cache(StatusCache(status, 300, create=True), tasks, pool, progress=False)
    command = LFID + ["data", "build", "--task-ids", ",".join(tasks), "--actions", "300",
                      "--status-cache", str(status), "--frames", "4",
                      "--quiet", "--workers", "2"]
    env = _env(sim_venv, eval_home)
    killed = tmp_path / "killed"
    in_store = lambda: list(killed.glob("samples/*/*/meta.json"))  # noqa: E731
    own_store = ["--samples", str(killed / "samples")]
    victim = subprocess.Popen(command + ["--out", str(killed)] + own_store, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _wait_for(lambda: len(in_store()) >= 2)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    done_before = len(in_store())
    assert 2 <= done_before < 8 and not (killed / "manifest.json").exists()
    # What a kill in the middle of writing a task leaves: its temporary folder.
    store = in_store()[0].parent.parent
    stale = store / f"{tasks[7].replace(':', '-')}.tmp-999999"
    stale.mkdir()
    (stale / "frames.bin").write_bytes(b"half a file")
    subprocess.run(command + ["--out", str(killed)] + own_store, env=env, check=True,
                   capture_output=True)
    clean = tmp_path / "clean"
    subprocess.run(command + ["--out", str(clean), "--samples", str(clean / "samples")], env=env,
                   check=True, capture_output=True)
    assert not list(store.glob("*.tmp-*")), "a temporary task folder was left behind"
    resumed, clean = _tree(killed), _tree(tmp_path / "clean")
    assert len([k for k in clean if k.endswith("meta.json")]) == 8
    manifests = [json.loads(tree.pop("manifest.json")) for tree in (resumed, clean)]
    for manifest in manifests:
        manifest.pop("created")  # a timestamp
    assert resumed == clean and manifests[0] == manifests[1]


def _evaluate_command(out: Path, *extra) -> list:
    return LFID + ["evaluate", "--scorer", "random", "--tasks-per-template", "1",
                   "--candidates", "500", "--workers", "2", "--quiet", "--out", str(out), *extra]


@pytest.fixture(scope="module")
def uninterrupted(sim_venv, eval_home, tmp_path_factory) -> dict:
    """The results of one evaluation run from start to end, which the killed
    and the sharded ones must give."""
    out = tmp_path_factory.mktemp("uninterrupted")
    done = subprocess.run(_evaluate_command(out), env=_env(sim_venv, eval_home),
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "random on ball_within_template fold 0 (test, 25 tasks, 500 candidates)" in done.stdout
    return json.loads((out / "results.json").read_text())


def _outcomes(results: dict) -> dict:
    """Per task, (attempts, solved): the simulations differ between runs (a
    round's lookahead depends on the tasks still open), the outcomes do not."""
    return {t: (r["attempts"], r["solved"]) for t, r in results["tasks"].items()}


def test_two_kills_in_a_row_lose_no_finished_task(sim_venv, tmp_path, eval_home, uninterrupted):
    """SIGKILL an evaluation twice, each time after more tasks are done; the
    third run finishes with exactly the uninterrupted results, and every task
    done before a kill is kept (never evaluated again)."""
    env = _env(sim_venv, eval_home)
    out = tmp_path / "killed"
    progress = out / "progress.jsonl"
    kept = []
    for wanted in (3, 9):
        victim = subprocess.Popen(_evaluate_command(out), env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        assert _wait_for(lambda: progress.exists()
                         and progress.read_text().count("\n") > wanted + len(kept))
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        text = progress.read_text()
        assert not (out / "results.json").exists(), "the evaluation finished before the kill"
        lines = text.split("\n")
        whole = [json.loads(line)["task"] for line in lines[1:-1]]
        assert whole[:len(kept)] == kept  # what was finished before stays finished
        kept = whole
    done = subprocess.run(_evaluate_command(out), env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    killed_results = json.loads((out / "results.json").read_text())
    assert _outcomes(killed_results) == _outcomes(uninterrupted)
    assert killed_results["auccess"] == uninterrupted["auccess"]
    assert killed_results["num_tasks"] == 25
    rows = [json.loads(line) for line in progress.read_text().splitlines()[1:]]
    assert sorted(r["task"] for r in rows) == sorted(uninterrupted["tasks"])  # each once


def test_evaluate_in_shards_and_merge_from_the_command_line(sim_venv, tmp_path, eval_home,
                                                            uninterrupted):
    env = _env(sim_venv, eval_home)
    for index in (0, 1):
        shard = subprocess.run(_evaluate_command(tmp_path / f"s{index}", "--shard", f"{index}/2"),
                               env=env, capture_output=True, text=True)
        assert shard.returncode == 0, shard.stderr
    merged = subprocess.run(LFID + ["merge", str(tmp_path / "merged"),
                                    str(tmp_path / "s0" / "results.json"),
                                    str(tmp_path / "s1" / "results.json")],
                            env=env, capture_output=True, text=True)
    assert merged.returncode == 0, merged.stderr
    a, b = uninterrupted, json.loads((tmp_path / "merged" / "results.json").read_text())
    assert _outcomes(a) == _outcomes(b)
    assert a["auccess"] == pytest.approx(b["auccess"])
    # The task selectors of every command: --templates and --task-ids.
    some = sorted(a["tasks"])[:4]
    picked = subprocess.run(_evaluate_command(tmp_path / "picked", "--task-ids", ",".join(some)),
                            env=env, capture_output=True, text=True)
    assert picked.returncode == 0, picked.stderr
    assert sorted(json.loads((tmp_path / "picked" / "results.json").read_text())["tasks"]) == some
    one = subprocess.run(_evaluate_command(tmp_path / "one", "--templates", "00003"), env=env,
                         capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    assert {t[:5] for t in json.loads((tmp_path / "one" / "results.json").read_text())["tasks"]} \
        == {"00003"}
    half = subprocess.run(LFID + ["merge", str(tmp_path / "m2"),
                                  str(tmp_path / "s0" / "results.json")],
                          env=env, capture_output=True, text=True)
    assert half.returncode == 2 and "cover every index" in half.stderr


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--shard", "2/2"], "shard must be i/N with 0 <= i < N"),
    (["evaluate", "--shard", "half"], "--shard must look like i/N"),
    (["evaluate", "--candidates", "0"], "candidates must be an integer from 1 to 100000"),
    (["cache", "build", "--shard", "1-of-2"], "--shard must look like i/N"),
    (["experiment", "demo", "--folds", "0,x"], "--folds takes comma-separated fold numbers"),
    (["experiment", "demo", "--folds", "12", "--dry-run"], "fold 12 is not 0..9"),
    (["experiment", "demo", "--slurm-account", "lab", "--dry-run"], "an option of --slurm"),
    (["experiment", "demo", "--pretrained", "vit"], "--pretrained takes FAMILY=SOURCE"),
])
def test_bad_arguments_are_one_sentence(sim_venv, eval_home, argv, message):
    done = subprocess.run(LFID + argv, env=_env(sim_venv, eval_home), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert message in done.stderr and "Traceback" not in done.stderr
    assert done.stderr.strip().count("\n") == 0


def test_one_ctrl_c_stops_an_evaluation_with_exit_130(sim_venv, tmp_path, eval_home):
    out = tmp_path / "interrupted"
    # SIGINT's default action in the child, even where the suite itself runs
    # as a background job (which a shell starts with SIGINT ignored).
    victim = subprocess.Popen(_evaluate_command(out), env=_env(sim_venv, eval_home),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert _wait_for(lambda: (out / "progress.jsonl").exists())
    # One Ctrl-C: the evaluation checks it between chunks and rounds, so it
    # cannot land in a finaliser and be dropped.
    victim.send_signal(signal.SIGINT)
    try:
        _, err = victim.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        victim.kill()
        victim.communicate()
        pytest.fail("one Ctrl-C did not stop the evaluation within 60 s")
    assert victim.returncode == 130 and "lfid: interrupted" in err, (victim.returncode, err[-1500:])
    assert "Traceback" not in err
    assert not (out / "results.json").exists()


def test_default_output_folders_are_under_the_home(sim_venv, tmp_path, fold0):
    """Without --out, evaluations and datasets go under $LFID_HOME (a Path
    joined with a name, not a Path plus a string)."""
    env = _env(sim_venv, tmp_path)
    task = fold0.test[0]
    done = subprocess.run(LFID + ["evaluate", "--scorer", "random", "--task-ids", task,
                                  "--candidates", "50", "--workers", "1", "--quiet"],
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-1000:]
    assert len(list((tmp_path / "store" / "eval").glob("random-within0-*/results.json"))) == 1
