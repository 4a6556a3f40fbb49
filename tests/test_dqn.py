"""PHYRE's DQN: scene datasets (frames 0), the FiLM network, and scoring with
the trunk once per task, on the real simulator."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lfid.errors import LfidError
from lfid.sim.frames import downsample
from lfid.tasks import standard_actions

ACTIONS = 300


@pytest.fixture(scope="module")
def scene_data(pool, fold0, tmp_path_factory):
    """A scene dataset (frames 0) of 2 train tasks and 1 test task, 64 px,
    every valid action of the first 300: {"train", "test", "cache", "tasks"}."""
    from lfid.data.build import DataConfig, build_dataset
    from lfid.data.cache import StatusCache, build_status_cache

    root = tmp_path_factory.mktemp("scene-data")
    train = tuple(sorted(next(t for t in fold0.train if t.startswith(p)) for p in ("00000", "00002")))
    test = (next(t for t in fold0.test if t.startswith("00000")),)
    cache = StatusCache(root / "status", ACTIONS, create=True)
    build_status_cache(cache, train + test, pool, progress=False)
    folders = {}
    for split, tasks in (("train", train), ("test", test)):
        config = DataConfig(split=split, tasks=tasks, num_actions=ACTIONS, positives=1000,
                            negatives=1000, resolution=64, frames=0)
        folders[split] = root / split
        build_dataset(config, folders[split], cache, pool, progress=False)
    return {**folders, "cache": cache, "tasks": train, "test_tasks": test}


def test_a_scene_dataset_holds_each_scene_and_every_valid_cached_action(scene_data, phyre_direct):
    from lfid.data.dataset import PhyreSamples

    data = PhyreSamples(scene_data["train"], mode="scene")
    truth = phyre_direct(task_ids=list(scene_data["tasks"]),
                         actions=[[0.5, 0.5, 0.5]] * len(scene_data["tasks"]))
    scenes = dict(zip(truth["scene_task_ids"].tolist(), truth["initial_scenes"]))
    standard = standard_actions(ACTIONS)
    x, y = data.__getitems__(np.arange(len(data)))
    for task in scene_data["tasks"]:
        rows = np.flatnonzero([data.task_id(i) == task for i in range(len(data))])
        # phyre's own initial scene (no ball), downsampled as every frame is
        assert np.array_equal(x.scenes[rows].numpy(),
                              np.broadcast_to(downsample(scenes[task], 64), (len(rows), 64, 64)))
        statuses = scene_data["cache"].statuses(task)
        valid = np.flatnonzero(statuses != 0)
        assert np.array_equal(np.sort(data.action_index[rows]), valid)  # every valid one
        assert np.array_equal(x.actions[rows].numpy(), standard[data.action_index[rows]])
        assert np.array_equal(y[rows].numpy(), (statuses[data.action_index[rows]] == 1))
    with pytest.raises(LfidError, match="only scene input reads"):
        PhyreSamples(scene_data["train"], mode="image")


def test_a_mirrored_scene_comes_with_its_mirrored_action(scene_data):
    from lfid.data.dataset import PhyreSamples

    plain = PhyreSamples(scene_data["train"], mode="scene")
    mirrored = PhyreSamples(scene_data["train"], mode="scene", augment=True, seed=3)
    rows = np.arange(64)
    flips = mirrored._flips(rows).numpy()
    assert 0 < flips.sum() < len(rows)
    a, _ = plain.__getitems__(rows)
    b, _ = mirrored.__getitems__(rows)
    assert torch.equal(b.scenes[flips], a.scenes[flips].flip(-1))
    assert torch.equal(b.scenes[~flips], a.scenes[~flips])
    torch.testing.assert_close(b.actions[flips, 0], 1 - a.actions[flips, 0])
    assert torch.equal(b.actions[flips, 1:], a.actions[flips, 1:])


def test_film_is_phyres_scale_and_shift_before_the_last_stage():
    """The action changes the logit only through FiLM on the third stage's
    features, ``features * scale + shift``: with the action network's last
    layer set to give scale 2 and shift 0.5 for every action, the head is the
    action-free network on 2 * features + 0.5."""
    from lfid.models import build_model

    torch.manual_seed(0)
    model = build_model("dqn", preset="cpu").eval()
    scenes = torch.randint(0, 7, (3, 64, 64), dtype=torch.uint8)
    actions = torch.rand(3, 3)
    with torch.no_grad():
        features = model.embed(scenes)
        assert features.shape == (3, 64, 4, 4)          # 64 px / 16, the third stage's width
        model.film.out.weight.zero_()
        model.film.out.bias.copy_(torch.cat([torch.full((64,), 2.0), torch.full((64,), 0.5)]))
        plain = model.reason(torch.nn.functional.adaptive_max_pool2d(
            model.last_stage(2 * features + 0.5), 1).flatten(1)).squeeze(-1)
        torch.testing.assert_close(model.head(features, actions), plain)


def test_dqn_trains_and_scores_with_its_trunk_once_per_task(scene_data, pool, tmp_path):
    """A few training steps from the scene dataset; the scorer's per-task
    trunk with per-candidate heads gives the scores of the plain batched
    forward, computes each task's trunk once per chunk, and the AUCCESS
    protocol runs on it."""
    from lfid.data.dataset import SceneActions
    from lfid.evaluate import NEEDS_SCENES, EvalConfig, evaluate, fetch_inputs
    from lfid.scoring import ModelScorer
    from lfid.train import train
    from lfid.recipes import preset_config

    config = preset_config("cpu", train_data=str(scene_data["train"]), model="dqn",
                           model_config={"preset": "cpu"}, input="scene", max_steps=6,
                           batch_size=8, log_every=2, checkpoint_every=6)
    summary = train(config, tmp_path / "run", progress=False)
    assert not summary["interrupted"]
    scorer = ModelScorer(tmp_path / "run")
    assert scorer.needs == NEEDS_SCENES
    tasks = [scene_data["tasks"][0]] * 40 + [scene_data["tasks"][1]] * 40
    actions = np.concatenate([standard_actions(40)] * 2)
    inputs = fetch_inputs(pool, scorer, tasks, actions)
    assert inputs.task_ids == scene_data["tasks"]
    calls = []
    embed = scorer.model.embed
    scorer.model.embed = lambda scenes: calls.append(len(scenes)) or embed(scenes)
    scores = scorer.score(tasks, np.arange(80) % 40, actions, inputs)
    assert calls == [1, 1]                              # one trunk per task
    scenes = torch.from_numpy(inputs.scenes[[0] * 40 + [1] * 40])
    with torch.no_grad():
        plain = scorer.model(SceneActions(scenes, torch.from_numpy(actions)))
    np.testing.assert_allclose(scores, plain.numpy(), rtol=1e-4, atol=1e-4)
    scorer.model.embed = embed
    results = evaluate(scorer, EvalConfig(split="test", candidates=ACTIONS,
                                          tasks=scene_data["test_tasks"]),
                       pool, tmp_path / "eval", progress=False)
    assert 0 <= results["auccess"] <= 100
    from lfid.report.heatmap import task_map  # P(success | action) beside the truth

    drawn = task_map(scene_data["test_tasks"][0], pool, scorer, num_actions=200)
    valid = drawn.statuses != 0
    assert np.isfinite(drawn.likelihood[valid]).all() and np.isnan(drawn.likelihood[~valid]).all()


def test_exp1_runs_dqn_with_phyres_recipe_at_the_paper_scale(tmp_path):
    """Every valid action of the 100k cache on 256 px scenes, 100,000 updates
    of batch 64, Adam 3e-4 cosine-annealed to 0, balanced, nothing else."""
    from lfid.experiment import SCALES, load_experiment, plan_experiment

    plan = plan_experiment(load_experiment("exp1"), SCALES["paper"], tmp_path, tmp_path,
                           setups=("within",), folds=(0,))
    cell = next(c for c in plan.cells if c.cell.id == "dqn")
    data = plan.stages[cell.train_data].config
    assert (data.frames, data.resolution, data.num_actions) == (0, 256, 100_000)
    assert data.positives == data.negatives == 100_000 and data.near_solved == 0
    run = plan.stages[cell.train].config
    assert (run.max_steps, run.batch_size, run.lr, run.lr_min, run.warmup) == \
        (100_000, 64, 3e-4, 0.0, 0.0)
    assert run.balanced and not run.augment and run.grad_clip is None
    assert run.balanced_draws and run.precision == "fp32"    # 32 + 32 draws, no autocast
    assert run.input == "scene" and run.model_config["preset"] == "paper"
    assert plan.stages[cell.evaluate].config.candidates == 10_000


def test_the_paper_dqn_has_phyres_stem_and_the_cpu_dqn_keeps_its_own():
    """Paper preset: 7 one-hot channels (phyre.NUM_COLORS) into a conv1 at
    nn.Conv2d's default init; cpu: the 8 channels its archived runs had."""
    from lfid.models import build_model

    paper = build_model("dqn", preset="paper", image_size=64)
    cpu = build_model("dqn", preset="cpu")
    assert paper.stem[0].in_channels == 7 and cpu.stem[0].in_channels == 8
    assert paper.lfid_config.get("phyre_stem") is True and "phyre_stem" not in cpu.lfid_config
    # PyTorch's default (Kaiming uniform, a=sqrt(5)) bounds every weight by
    # 1/sqrt(fan_in); timm's Kaiming normal (fan_out) exceeds it.
    bound = 1 / (7 * 7 * 7) ** 0.5
    assert paper.stem[0].weight.abs().max() <= bound < cpu.stem[0].weight.abs().max()
    scenes = torch.full((2, 64, 64), 7, dtype=torch.uint8)   # light red: no channel of its own
    assert paper.embed(scenes).shape[0] == 2


def test_dqn_o_fine_tunes_after_each_task_and_resumes_to_the_same_weights(
        scene_data, pool, fold0, tmp_path):
    """DQN-O (PHYRE's --dqn-finetune-iterations): the network learns from each
    task's attempts, the run on disk stays as trained, and an interrupted
    evaluation replays the attempts to the very weights of an uninterrupted one."""
    from lfid.evaluate import EvalConfig, evaluate
    from lfid.scoring import ModelScorer, OnlineDqnScorer
    from lfid.train import train
    from lfid.recipes import preset_config

    config = preset_config("cpu", train_data=str(scene_data["train"]), model="dqn",
                           model_config={"preset": "cpu"}, input="scene", max_steps=4,
                           batch_size=8, log_every=2, checkpoint_every=4)
    train(config, tmp_path / "run", progress=False)
    tasks = tuple(next(t for t in fold0.test if t.startswith(p)) for p in ("00000", "00002", "00013"))
    evaluation = EvalConfig(split="test", candidates=ACTIONS, tasks=tasks)
    trained = {k: v.clone() for k, v in ModelScorer(tmp_path / "run").model.state_dict().items()}
    whole = OnlineDqnScorer(tmp_path / "run", finetune_iterations=3)
    assert whole.name.startswith("dqn-o:") and whole.describe()["online"]["finetune_iterations"] == 3
    results = evaluate(whole, evaluation, pool, tmp_path / "whole", progress=False)
    tuned = whole.model.state_dict()
    learned = [k for k, _ in whole.model.named_parameters() if not torch.equal(tuned[k], trained[k])]
    assert learned                                                       # its weights moved
    on_disk = ModelScorer(tmp_path / "run").model.state_dict()
    assert all(torch.equal(on_disk[k], trained[k]) for k in trained)     # the run did not
    assert not whole.model.training                                      # ranks in eval mode

    folder = tmp_path / "cut"
    evaluate(OnlineDqnScorer(tmp_path / "run", finetune_iterations=3), evaluation, pool, folder,
             progress=False)
    lines = (folder / "progress.jsonl").read_text().splitlines()
    (folder / "progress.jsonl").write_text("\n".join(lines[:3]) + "\n")
    (folder / "results.json").unlink()
    resumed = OnlineDqnScorer(tmp_path / "run", finetune_iterations=3)
    again = evaluate(resumed, evaluation, pool, folder, progress=False)
    assert again["tasks"] == results["tasks"]
    state = resumed.model.state_dict()
    assert all(torch.equal(state[k], tuned[k]) for k in tuned)
    with pytest.raises(LfidError, match="fine-tune iterations"):
        OnlineDqnScorer(tmp_path / "run", finetune_iterations=0)
