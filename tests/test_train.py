"""The training loop at CPU scale on real data: schedule, checkpoints, resume,
DDP, and a tiny train + evaluate end to end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from lfid.errors import LfidError
from lfid.evaluate import EvalConfig, evaluate
from lfid.scoring import ModelScorer
from lfid.runs import load_model
from lfid.train import TrainConfig, cosine_lr, load_checkpoint, train


def _config(tiny_data, **kwargs):
    base = dict(train_data=str(tiny_data["train"]), dev_data=str(tiny_data["dev"]), model="vit",
                model_config={"preset": "cpu"}, epochs=2, batch_size=16, lr=1e-3, lr_min=1e-5,
                log_every=2, checkpoint_every=3)
    return TrainConfig(**{**base, **kwargs})


def test_cosine_schedule_values():
    assert cosine_lr(0, 100, 1e-4, 1e-6) == pytest.approx(1e-4)
    assert cosine_lr(50, 100, 1e-4, 1e-6) == pytest.approx((1e-4 + 1e-6) / 2)
    assert cosine_lr(100, 100, 1e-4, 1e-6) == pytest.approx(1e-6)
    values = [cosine_lr(s, 100, 1e-4, 1e-6) for s in range(101)]
    assert all(a >= b for a, b in zip(values, values[1:])), "anneals, never oscillates"


def test_warmup_rises_linearly_then_decays_over_the_rest():
    values = [cosine_lr(s, 100, 1e-3, 1e-5, warmup=0.1) for s in range(101)]
    assert values[:10] == pytest.approx([1e-3 * (s + 1) / 10 for s in range(10)])
    assert values[10] == pytest.approx(1e-3) and values[100] == pytest.approx(1e-5)
    assert values[55] == pytest.approx((1e-3 + 1e-5) / 2), "the decay spans the 90 steps left"
    assert all(a >= b for a, b in zip(values[10:], values[11:]))
    with pytest.raises(LfidError, match="warmup is a fraction"):
        TrainConfig(train_data="x", warmup=1.0)


def test_a_run_writes_its_files_and_anneals(tiny_data, tmp_path):
    config = _config(tiny_data)
    summary = train(config, tmp_path, progress=False)
    assert not summary["interrupted"] and summary["steps"] == summary["total_steps"]
    for name in ("config.json", "metrics.jsonl", "summary.json", "checkpoints/last.pt"):
        assert (tmp_path / name).exists(), name
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if r["split"] == "train"]
    dev_rows = [r for r in rows if r["split"] == "dev"]
    lrs = [r["lr"] for r in train_rows]
    assert lrs == sorted(lrs, reverse=True) and lrs[-1] == pytest.approx(1e-5)
    assert [r["step"] for r in train_rows] == list(range(2, summary["total_steps"] + 1, 2))
    # The last dev row is the final model on the dev set, recomputed here.
    from lfid.data.dataset import PhyreSamples

    dev = PhyreSamples(tiny_data["dev"])
    model, _ = load_model(tmp_path)
    x, y = dev.__getitems__(list(range(len(dev))))
    with torch.no_grad():
        logits = model(x)
    assert len(dev_rows) == 2 and dev_rows[-1]["samples"] == len(dev)
    assert dev_rows[-1]["accuracy"] == pytest.approx(((logits > 0).float() == y).float().mean().item())
    assert dev_rows[-1]["bce"] == pytest.approx(
        torch.nn.functional.binary_cross_entropy_with_logits(logits, y).item(), rel=1e-5)


def test_checkpoint_round_trip(tiny_data, tmp_path):
    train(_config(tiny_data, epochs=1), tmp_path, progress=False)
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert {"model", "optimizer", "scheduler", "step", "rng", "model_config", "train_config"} <= set(state)
    model, config = load_model(tmp_path)  # no command line: the checkpoint describes the model
    assert config == _config(tiny_data, epochs=1)
    for key, value in model.state_dict().items():
        torch.testing.assert_close(value, state["model"][key])


def test_an_interrupted_run_resumes_to_the_same_weights(tiny_data, tmp_path):
    config = _config(tiny_data, augment=True)
    train(config, tmp_path / "straight", progress=False)
    first = train(config, tmp_path / "resumed", progress=False, stop_after_steps=5)
    assert first["interrupted"] and first["steps"] == 5
    second = train(config, tmp_path / "resumed", progress=False)
    assert not second["interrupted"] and second["steps"] == second["total_steps"]
    straight = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")["model"]
    resumed = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")["model"]
    for key in straight:  # equal only if the optimizer's moments were resumed too
        assert torch.equal(straight[key], resumed[key]), key

    def rows(run):
        return [(r["step"], r["lr"]) for r in map(json.loads, (tmp_path / run / "metrics.jsonl")
                                                   .read_text().splitlines()) if r["split"] == "train"]

    # The second call ran only the steps after 5, on the resumed schedule:
    # the same (step, lr) rows as the straight run, none twice.
    assert rows("resumed") == rows("straight")


def test_a_resumed_run_reports_the_training_time_of_every_call(tiny_data, tmp_path):
    """The recorded cost of an interrupted run (the checkpoint's "seconds",
    summary["seconds"], the record's train_seconds) covers the steps before the
    interruption too, not only the last call's.

    A run trained in three calls: each call's checkpoint adds its own time to
    what the checkpoint before it held, and the finished run's summary reports
    no less than the last interrupted checkpoint. The comparisons are against the
    checkpoints, not between summaries: a summary is read after its save, a
    checkpoint's figure before it, so two summaries differ by how long two saves
    took and one step's call may not outlast another call's save."""
    config = _config(tiny_data)

    def recorded_seconds() -> float:
        return load_checkpoint(tmp_path / "checkpoints" / "last.pt")["seconds"]

    first = train(config, tmp_path, progress=False, stop_after_steps=1)
    after_first = recorded_seconds()
    total = first["total_steps"]
    second = train(config, tmp_path, progress=False, stop_after_steps=total - 1)
    assert second["interrupted"] and second["steps"] == total - 1
    after_second = recorded_seconds()
    third = train(config, tmp_path, progress=False)
    assert not third["interrupted"]
    assert 0 < after_first < after_second < recorded_seconds()
    # The summary is rounded to 0.01 s; rounding never reverses an order.
    assert third["seconds"] >= round(after_second, 2)


def test_a_moving_average_run_is_scored_and_resumed_with_its_averaged_weights(tiny_data, tmp_path):
    config = _config(tiny_data, ema=0.9)
    train(config, tmp_path / "straight", progress=False)
    train(config, tmp_path / "resumed", progress=False, stop_after_steps=5)
    train(config, tmp_path / "resumed", progress=False)
    straight = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    resumed = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    for key in straight["ema"]:  # the average resumes too, not restarted from the weights
        torch.testing.assert_close(straight["ema"][key], resumed["ema"][key])
    assert any(not torch.equal(straight["ema"][k], straight["model"][k]) for k in straight["model"])
    model, _ = load_model(tmp_path / "straight")
    for key, value in model.state_dict().items():  # scored with the average
        torch.testing.assert_close(value, straight["ema"][key])
    # The last dev row is the averaged model's.
    from lfid.data.dataset import PhyreSamples

    dev = PhyreSamples(tiny_data["dev"])
    x, y = dev.__getitems__(list(range(len(dev))))
    with torch.no_grad():
        logits = model(x)
    rows = [json.loads(r) for r in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    assert [r for r in rows if r["split"] == "dev"][-1]["bce"] == pytest.approx(
        torch.nn.functional.binary_cross_entropy_with_logits(logits, y).item(), rel=1e-5)
    with pytest.raises(LfidError, match="ema is a decay"):
        _config(tiny_data, ema=1.0)


def test_init_seed_and_data_seed_each_set_their_own_randomness(tiny_data, tmp_path):
    """init_seed fixes the weights and data_seed the batch order and mirroring,
    apart from each other: with both set, ``seed`` changes nothing, and
    changing either one alone changes the run."""
    def weights(name, **seeds):
        train(_config(tiny_data, epochs=1, augment=True, **seeds), tmp_path / name, progress=False)
        return load_checkpoint(tmp_path / name / "checkpoints" / "last.pt")["model"]

    plain = weights("plain", seed=0)
    both_pinned = weights("pinned", seed=5, init_seed=0, data_seed=0)
    assert all(torch.equal(plain[k], both_pinned[k]) for k in plain)
    other_order = weights("order", seed=0, data_seed=1)
    other_init = weights("init", seed=0, init_seed=1)
    for other in (other_order, other_init):
        assert any(not torch.equal(plain[k], other[k]) for k in plain)


def test_a_seed_pinned_to_the_seed_is_the_same_run_and_stays_pinned(tiny_data):
    """An init_seed or data_seed equal to ``seed`` trains the same run as
    none, so it leaves the identity (the run id) as it was; the config keeps
    it, so replacing the seed does not silently unpin it."""
    assert (_config(tiny_data, seed=2, data_seed=2, init_seed=2).identity()
            == _config(tiny_data, seed=2).identity())
    assert _config(tiny_data, seed=2, data_seed=2).identity() == _config(tiny_data, seed=2).identity()
    assert _config(tiny_data, seed=2, init_seed=0).identity()["init_seed"] == 0
    repinned = replace(_config(tiny_data, seed=2, init_seed=2), seed=3)
    assert repinned.weights_seed == 2 and repinned.order_seed == 3
    assert repinned.identity()["init_seed"] == 2
    with pytest.raises(LfidError, match="data_seed must be a non-negative integer"):
        _config(tiny_data, data_seed=-1)


def test_runs_stored_before_the_ema_field_keep_their_identity(tiny_data):
    """A field added later is left out of config.json and the run id while at
    its default, so the runs stored before it are reused, not retrained."""
    plain, averaged = _config(tiny_data), _config(tiny_data, ema=0.99)
    assert "ema" not in plain.identity() and averaged.identity()["ema"] == 0.99
    from dataclasses import asdict

    from lfid.train_config import LATER_FIELDS

    before = {k: v for k, v in json.loads(json.dumps(asdict(plain))).items()
              if k not in LATER_FIELDS}
    assert plain.identity() == before


def test_ranks_take_disjoint_slices_of_the_same_global_batches():
    from lfid.train import epoch_batches

    order = np.random.default_rng(0).permutation(100)
    one = epoch_batches(order, 16)
    ranks = [epoch_batches(order, 16, rank, 2) for rank in (0, 1)]
    assert len(one) == len(ranks[0]) == len(ranks[1]) == 6
    for whole, first, second in zip(one, *ranks):
        assert not set(first) & set(second)
        np.testing.assert_array_equal(np.concatenate([first, second]), whole)


def test_two_process_gloo_ddp_equals_one_process(tiny_data, tmp_path):
    """2 gloo ranks with a global batch of 16 end with the weights of one
    process with batch 16 (to float tolerance), so the gradients were averaged
    over disjoint halves; only rank 0 writes (each step logged once)."""
    def run(out, ranks):
        launcher = ([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                     "--master_port", "29517", "-m", "lfid.cli"] if ranks == 2
                    else [sys.executable, "-m", "lfid.cli"])
        command = launcher + ["train", "--model", "vit", "--train-data", str(tiny_data["train"]),
                              "--dev-data", str(tiny_data["dev"]), "--max-steps", "3",
                              "--batch-size", "16", "--log-every", "1", "--out", str(out),
                              "--quiet"]
        done = subprocess.run(command, capture_output=True, text=True, timeout=300,
                              env=dict(os.environ, OMP_NUM_THREADS="1"))
        assert done.returncode == 0, done.stderr[-2000:]
        return load_checkpoint(out / "checkpoints" / "last.pt")["model"]

    two, one = run(tmp_path / "two", 2), run(tmp_path / "one", 1)
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 3
    differences = {k: (two[k].float() - one[k].float()).abs().max().item() for k in one}
    assert max(differences.values()) < 1e-4, sorted(differences.items(), key=lambda kv: -kv[1])[:3]
    rows = [json.loads(line) for line in (tmp_path / "two" / "metrics.jsonl").read_text()
            .splitlines()]
    assert [r["step"] for r in rows if r["split"] == "train"] == [1, 2, 3]
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(
        p.name for p in (tmp_path / "one").iterdir())


def _rank_pids(parent: int) -> dict:
    """LOCAL_RANK -> pid of torchrun's worker processes."""
    found = {}
    for child in subprocess.run(["pgrep", "-P", str(parent)], capture_output=True,
                                text=True).stdout.split():
        try:
            environ = open(f"/proc/{child}/environ", "rb").read().split(b"\0")
        except OSError:
            continue
        for item in environ:
            if item.startswith(b"LOCAL_RANK="):
                found[int(item.split(b"=")[1])] = int(child)
    return found


def _interrupt_rank_one(tiny_data, out) -> tuple:
    """Start 2 gloo ranks on a tiny ViT, SIGINT rank 1 alone once steps are
    logged; (torchrun's exit code, stderr, the command). A rank that does not
    agree to stop blocks its partner in an all-reduce: torchrun then does not
    exit, and the test ends the tree and fails."""
    import signal
    import time

    from lfid.train_job import kill_process_tree

    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
               "--master_port", "29518", "-m", "lfid.cli", "train", "--model", "vit",
               "--train-data", str(tiny_data["train"]), "--max-steps", "150", "--batch-size", "16",
               "--log-every", "1", "--checkpoint-every", "1000", "--out", str(out), "--quiet"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    # Its own session: a hang is ended with the whole tree, ranks included
    # (ending torchrun alone once left both ranks blocked in an all-reduce).
    launcher = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=env, start_new_session=True)
    metrics = out / "metrics.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (metrics.exists() and metrics.read_text().count("\n") >= 1):
        time.sleep(0.1)
    ranks = _rank_pids(launcher.pid)
    assert 1 in ranks, f"no rank 1 among {ranks}"
    os.kill(ranks[1], signal.SIGINT)
    try:
        _, err = launcher.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        kill_process_tree(launcher)
        pytest.fail("a rank hung after another was interrupted")
    return launcher.returncode, err, command, env


def test_ddp_ranks_stop_together_when_one_is_interrupted(tiny_data, tmp_path):
    """SIGINT to rank 1 alone: both ranks agree to stop at the same step,
    rank 0 saves that step, and torchrun exits (no rank left blocking in an
    all-reduce). In the quick suite: the train.agree all-reduce is what it
    guards (once two ranks sat blocked for 30 minutes)."""
    code, err, _, _ = _interrupt_rank_one(tiny_data, tmp_path)
    assert code == 0, err[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and 0 < summary["steps"] < 150
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["step"] == summary["steps"]


# Slow (+15 s for the second launch): opt-in with `make test-slow`. The quick
# suite keeps the stop itself (above) and, in one process, the resume to the
# same weights (test_an_interrupted_run_resumes_to_the_same_weights).
@pytest.mark.slow
def test_an_interrupted_ddp_run_resumes_to_the_end(tiny_data, tmp_path):
    """The same command resumes the interrupted 2-rank run to its last step,
    each step logged once."""
    code, err, command, env = _interrupt_rank_one(tiny_data, tmp_path)
    assert code == 0, err[-2000:]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    resumed = json.loads((tmp_path / "summary.json").read_text())
    assert not resumed["interrupted"] and resumed["steps"] == 150
    steps = [json.loads(line)["step"] for line in (tmp_path / "metrics.jsonl").read_text()
             .splitlines()]
    assert steps == list(range(1, 151)), "the resumed run ran only the remaining steps, once each"


def test_micro_batches_accumulate_to_the_gradient_of_one_batch(tiny_data):
    """4 x 32 accumulated equals one pass of 128, to float tolerance."""
    from lfid.data.dataset import PhyreSamples
    from lfid.models import build_model
    from lfid.train import TrainingObjective, accumulate_gradients

    data = PhyreSamples(tiny_data["train"])
    x, y = data.__getitems__([i % len(data) for i in range(128)])
    torch.manual_seed(0)
    model = build_model("vit", preset="cpu")
    objective = TrainingObjective(model, "fp32", torch.device("cpu"))
    grads = []
    for micro in (None, 32):
        model.zero_grad(set_to_none=True)
        out = accumulate_gradients(objective, x, y, 0.0, micro)
        grads.append(({n: p.grad.clone() for n, p in model.named_parameters()}, out["loss"]))
    (whole, loss_whole), (parts, loss_parts) = grads
    torch.testing.assert_close(loss_parts, loss_whole)
    for name in whole:
        torch.testing.assert_close(parts[name], whole[name], rtol=1e-4, atol=1e-6)


def test_a_micro_batched_checkpointed_run_trains(tiny_data, tmp_path):
    summary = train(_config(tiny_data, max_steps=2, micro_batch=4, grad_checkpointing=True),
                    tmp_path, progress=False)
    assert summary["steps"] == 2 and not summary["interrupted"]
    with pytest.raises(LfidError, match="micro_batch must be an integer from 1 to batch_size"):
        _config(tiny_data, micro_batch=32)


def test_recipes_clip_gradients_only_on_cpu():
    from lfid.train import preset_config

    paper = preset_config("paper", train_data="d")
    assert paper.grad_clip is None and (paper.lr, paper.batch_size, paper.epochs) == (1e-4, 128, 10)
    assert preset_config("cpu", train_data="d").grad_clip == 1.0
    tsf = preset_config("paper", train_data="d", model="timesformer")
    assert tsf.grad_checkpointing and tsf.micro_batch == 32 and tsf.batch_size == 128
    assert not preset_config("paper", train_data="d", model="vit").grad_checkpointing


def test_a_checkpoint_that_carries_code_is_refused(tmp_path):
    """Checkpoints load with weights_only: a pickled callable is not run."""
    path = tmp_path / "checkpoints" / "last.pt"
    path.parent.mkdir(parents=True)
    torch.save({"model": {}, "step": 0, "hook": os.system}, path)
    with pytest.raises(LfidError, match="holds objects other than tensors"):
        load_checkpoint(path)
    with pytest.raises(LfidError, match="holds objects other than tensors"):
        load_model(tmp_path)


def test_train_then_evaluate_end_to_end(tiny_data, pool, cache_dir, tmp_path, fold0):
    train(_config(tiny_data, epochs=1), tmp_path / "run", progress=False)
    scorer = ModelScorer(tmp_path / "run")
    assert scorer.needs == "first_frames"
    tasks = tuple(t for t in fold0.test if t.startswith(("00000", "00002")))[:2]
    results = evaluate(scorer, EvalConfig(candidates=100, tasks=tasks), pool,
                       tmp_path / "eval", progress=False)
    assert set(results["tasks"]) == set(tasks)
    # The protocol replayed on the model's own ranking and the real statuses.
    from replay import walk

    from lfid.evaluate import rank_candidates
    from lfid.tasks import standard_actions

    actions = standard_actions(100)
    for task_id in tasks:
        inputs = pool.first_frames([task_id] * 100, actions, resolution=scorer.resolution)
        order = rank_candidates(scorer.score([task_id] * 100, np.arange(100), actions, inputs))
        statuses = pool.statuses([task_id] * 100, actions)
        row = results["tasks"][task_id]
        assert (row["attempts"], row["solved"]) == walk(statuses[order])
    assert results["scorer"]["model"]["name"] == "vit"
    assert (tmp_path / "eval" / "results.json").exists()


@pytest.mark.parametrize("kwargs, message", [
    ({"input": "video"}, "input must be image, clip or scene"),
    ({"precision": "fp8"}, "precision must be one of"),
    ({"batch_size": 0}, "batch_size must be a positive integer"),
    ({"lr": 1e-3, "lr_min": 1e-2}, "lr_min <= lr"),
    ({"num_frames": 4}, "image input uses one frame"),
])
def test_bad_configs_fail_clearly(tiny_data, kwargs, message):
    with pytest.raises(LfidError, match=message):
        _config(tiny_data, **kwargs)


def test_guards(tiny_data, tmp_path):
    with pytest.raises(LfidError, match="smaller than one batch"):
        train(_config(tiny_data, batch_size=4096), tmp_path / "a", progress=False)
    with pytest.raises(LfidError, match="The loss became"):
        train(_config(tiny_data, lr=1e30, lr_min=1e30, grad_clip=None), tmp_path / "b",
              progress=False)
    train(_config(tiny_data, epochs=1), tmp_path / "c", progress=False)
    with pytest.raises(LfidError, match="another config"):
        train(_config(tiny_data, epochs=1, seed=3), tmp_path / "c", progress=False)


def test_mirrored_scoring_is_the_mean_over_the_input_and_its_mirror(tiny_data, pool, tmp_path):
    from lfid.sim.pool import FirstFrames
    from lfid.tasks import standard_actions

    train(_config(tiny_data, epochs=1), tmp_path / "run", progress=False)
    plain, mirrored = ModelScorer(tmp_path / "run"), ModelScorer(tmp_path / "run", mirror=True)
    assert mirrored.describe()["mirror"] and "mirror" not in plain.describe()
    frames = pool.first_frames(["00000:001"] * 16, standard_actions(16), resolution=64)
    flipped = FirstFrames(frames=frames.frames[:, :, ::-1].copy(), valid=frames.valid)
    args = (["00000:001"] * 16, np.arange(16), standard_actions(16))
    a, b = plain.score(*args, frames), plain.score(*args, flipped)
    assert not np.allclose(a, b), "the trained model is not mirror-symmetric by itself"
    np.testing.assert_allclose(mirrored.score(*args, frames), (a + b) / 2, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mirrored.score(*args, flipped), mirrored.score(*args, frames),
                               rtol=1e-5, atol=1e-6)


def test_gd_timesformer_trains_and_its_scorer_sees_the_dataset_frames(tiny_data, pool, cache_dir,
                                                                      tmp_path, fold0):
    """Ground-truth dynamics: a clip model trained on 2 frames at 1 s; its
    scorer asks the pool for rollouts and gets exactly what training saw."""
    from lfid.data.dataset import PhyreSamples

    config = _config(tiny_data, model="timesformer",
                     model_config={"preset": "cpu", "num_frames": 2}, input="clip", num_frames=2,
                     epochs=1)
    train(config, tmp_path / "run", progress=False)
    scorer = ModelScorer(tmp_path / "run")
    assert scorer.needs == "rollouts" and scorer.max_frames == 2
    data = PhyreSamples(tiny_data["train"], mode="clip", num_frames=2)
    rows = list(range(0, len(data), max(1, len(data) // 12)))
    task_ids = [data.task_id(i) for i in rows]
    inputs = pool.rollouts(task_ids, data.actions[rows], max_frames=2, resolution=64)
    assert (scorer._colour_frames(inputs) == data.colour_frames(rows)).all()
    tasks = tuple(t for t in fold0.test if t.startswith("00000"))[:1]
    results = evaluate(scorer, EvalConfig(candidates=60, tasks=tasks), pool,
                       tmp_path / "eval", progress=False)
    # Its rollouts are truncated to the 2 frames it reads (no run solves in
    # 61 steps): only validity is revealed, so exactly the valid attempts
    # are simulated, each once.
    assert results["scorer_needs"] == "rollouts"
    task = results["tasks"][tasks[0]]
    assert task["simulations"] == task["attempts"] > 0


def test_input_kind_must_match_the_model(tiny_data, tmp_path):
    with pytest.raises(LfidError, match="takes clip input"):
        train(_config(tiny_data, model="timesformer"), tmp_path, progress=False)


@pytest.mark.parametrize("model, extra, clip", [
    ("timm:resnet18", ["--grad-clip", "none"], None),
    ("timm:vit_tiny_patch16_224", ["--grad-clip", "0.5"], 0.5),
])
def test_cli_trains_any_timm_model_and_sets_clipping_both_ways(tiny_data, tmp_path, capsys, model,
                                                               extra, clip):
    """Unregistered timm models (a CNN and a transformer) train one step from
    the command line (its entry point, in this process: a fresh interpreter
    would only add the imports); --grad-clip none turns the cpu recipe's
    clipping off."""
    from lfid.cli import main

    out = tmp_path / "run"
    assert main(["train", "--model", model, "--train-data", str(tiny_data["train"]),
                 "--max-steps", "1", "--batch-size", "8", "--out", str(out), "--quiet",
                 *extra]) == 0, capsys.readouterr().err[-2000:]
    config = json.loads((out / "config.json").read_text())
    assert config["model"] == model and config["grad_clip"] == clip
    assert json.loads((out / "summary.json").read_text())["steps"] == 1
    capsys.readouterr()
    # The config refuses it, in one line, before the missing dataset is even looked for.
    assert main(["train", "--train-data", "x", "--grad-clip", "-1"]) == 2
    assert capsys.readouterr().err.strip() == ("lfid: error: grad_clip must be positive or "
                                               "None, got -1.0.")


@pytest.mark.parametrize("name", ["vit", "swin", "beit"])
def test_an_image_classifier_learns_a_few_real_samples(tiny_data, name):
    """Each tiny LfI family drives its BCE towards zero on 8 real first frames
    (4 solved, 4 not): the model, its input path and the loss can learn."""
    from lfid.data.dataset import PhyreSamples
    from lfid.models import build_model

    data = PhyreSamples(tiny_data["train"])
    rows = list(np.flatnonzero(data.labels == 1)[:4]) + list(np.flatnonzero(data.labels == 0)[:4])
    x, y = data.__getitems__(rows)
    torch.manual_seed(0)
    model = build_model(name, preset="cpu")
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(150):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(x), y)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[0] > 0.5 and losses[-1] < 0.05, (losses[0], losses[-1])


def test_loader_workers_do_not_change_what_a_run_learns(tiny_data, tmp_path):
    config = _config(tiny_data, max_steps=4, augment=True)
    train(config, tmp_path / "thread", progress=False)
    train(config, tmp_path / "workers", progress=False, loader_workers=2)
    a = load_checkpoint(tmp_path / "thread" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "workers" / "checkpoints" / "last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_channels_last_trains_and_scores_the_same_model_to_float_rounding(tiny_data, tmp_path):
    """The channels-last lever: a run trained with it ends with the weights of
    the plain run (to float rounding: where a gradient is near 0, rounding can
    flip the sign of Adam's step, so by up to 2 lr a step; batch-norm statistics
to a relative 1e-3), keeps its config id
    apart, and is scored
    in that order by default, to the plain scores' rounding, under an
    evaluation fingerprint of its own."""
    base = TrainConfig(train_data=str(tiny_data["train"]), model="pixel-resnet", max_steps=3,
                       batch_size=8, log_every=1)
    plain, fast = tmp_path / "plain", tmp_path / "fast"
    train(base, plain, progress=False)
    train(replace(base, channels_last=True), fast, progress=False)
    assert base.identity() != replace(base, channels_last=True).identity()
    assert "channels_last" not in base.identity()  # earlier runs keep their ids
    a, b = (load_checkpoint(run / "checkpoints" / "last.pt")["model"] for run in (plain, fast))
    kernels = [k for k, v in a.items() if v.dim() == 4 and v.shape[1] > 1 and v.shape[2] > 1]
    assert all(b[k].is_contiguous(memory_format=torch.channels_last) for k in kernels)
    assert not any(a[k].is_contiguous(memory_format=torch.channels_last) for k in kernels)
    for key in a:
        torch.testing.assert_close(a[key].contiguous(), b[key].contiguous(), rtol=1e-3,
                                   atol=2 * base.lr * base.max_steps + 1e-6)
    scorers = ModelScorer(plain), ModelScorer(fast)
    assert not scorers[0].channels_last and scorers[1].channels_last
    conv = next(m.weight for m in scorers[1].model.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.is_contiguous(memory_format=torch.channels_last)
    assert "channels_last" not in scorers[0].describe() and scorers[1].describe()["channels_last"]
    frames = np.random.default_rng(0).integers(0, 7, (16, 64, 64)).astype(np.uint8)
    inputs = type("FirstFrames", (), {"frames": frames})()
    same = ModelScorer(plain, channels_last=True)  # the plain run's weights, reordered
    np.testing.assert_allclose(same.score(None, None, None, inputs),
                               scorers[0].score(None, None, None, inputs), rtol=1e-4, atol=1e-5)
