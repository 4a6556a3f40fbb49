"""A model family from an outside package, found through the entry-point
group ``lfid.models`` without touching lfid's source: a package (a module
and its dist-info, as pip would install it) on the path, then `lfid models`,
`lfid train` and `lfid evaluate` with it; a broken package is reported in
one line and left out; a family whose models miss the contract is refused
when first built."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from lfid.errors import LfidError

LFID = [sys.executable, "-m", "lfid.cli"]
PLUGIN = '''
"""A model family from outside lfid: a small MLP on first frames (LfI)."""
import torch.nn as nn

from lfid.models import choice, integer, register_model


class TinyMLP(nn.Module):
    input_kind = "image"

    def __init__(self, image_size: int, hidden: int):
        super().__init__()
        self.image_size = image_size
        self.net = nn.Sequential(nn.Flatten(), nn.Linear(3 * image_size ** 2, hidden), nn.ReLU(),
                                 nn.Linear(hidden, 1))

    def forward(self, images):  # (B, 3, H, W) in [0, 1] -> (B,) logits
        return self.net(images).squeeze(-1)


@register_model("tiny-mlp", schema={"preset": choice("paper", "cpu"),
                                    "image_size": integer(8, 512, nullable=True),
                                    "hidden": integer(1, 4096)},
                train_defaults={"cpu": {"lr": 0.02, "warmup": 0.0}})
def build(preset="cpu", image_size=None, hidden=16):
    return TinyMLP(image_size or 64, hidden)
'''


AGENT = '''
"""An agent from outside lfid: try the balls placed furthest left first."""
import numpy as np

from lfid.scorers import register_scorer


class LeftFirst:
    name, needs = "left-first", "nothing"

    def describe(self):
        return {"name": self.name}

    def score(self, task_ids, candidate_indices, actions, inputs):
        return -np.asarray(actions)[:, 0]  # x of the ball: smaller first


@register_scorer("left-first")
def build(context):
    """Balls placed furthest left first."""
    return LeftFirst()
'''


def _package(root, name, module_text, entry_name, group="lfid.models"):
    """A module and its dist-info under ``root``, as `pip install` leaves them."""
    (root / f"{name}.py").write_text(module_text)
    info = root / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name.replace('_', '-')}\n"
                                   f"Version: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n{entry_name} = {name}\n")
    (info / "RECORD").write_text("")


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    _package(root, "lfid_tinyplug", PLUGIN, "tiny")
    _package(root, "lfid_brokenplug", "raise RuntimeError('this package is broken')\n", "broken")
    _package(root, "lfid_leftagent", AGENT, "left", group="lfid.scorers")
    return dict(os.environ, PYTHONPATH=str(root))


def test_an_outside_agent_evaluates_and_runs_in_an_experiment(plugin_env, fold0, tmp_path):
    """A scorer from the entry-point group lfid.scorers: listed with its
    package, ranked by `lfid evaluate --scorer`, and a cell of an experiment
    file, without touching lfid's source."""
    import json

    listed = subprocess.run(LFID + ["scorers"], capture_output=True, text=True, env=plugin_env)
    assert listed.returncode == 0, listed.stderr
    row = next(line for line in listed.stdout.splitlines() if line.startswith("left-first"))
    assert row.split() == ["left-first", "lfid-leftagent", "0.1", "(entry", "point", "left)"]
    tasks = ",".join(fold0.test[:2])
    scored = subprocess.run(LFID + ["evaluate", "--scorer", "left-first", "--task-ids", tasks,
                                    "--candidates", "50", "--out", str(tmp_path / "eval"),
                                    "--quiet"], capture_output=True, text=True, env=plugin_env)
    assert scored.returncode == 0, scored.stderr
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert results["scorer"] == {"name": "left-first"} and results["num_tasks"] == 2
    (tmp_path / "left.yaml").write_text(
        "name: left\ntitle: Left first\nquestion: Is left first better than RAND?\n"
        "setups: [within]\nfolds: [0]\ncells:\n"
        "  - {id: left, label: left first, scorer: left-first}\n")
    ran = subprocess.run(LFID + ["experiment", str(tmp_path / "left.yaml"), "--scale", "cpu",
                                 "--home", str(tmp_path / "home"), "--quiet"],
                         capture_output=True, text=True, env=plugin_env)
    assert ran.returncode == 0, ran.stderr
    record = json.loads(next((tmp_path / "home").rglob("record.json")).read_text())
    rows = {r["cell"]: r for r in record["records"]}
    assert rows["left"]["eval"]["num_tasks"] == 50
    unknown = subprocess.run(LFID + ["evaluate", "--scorer", "right-first", "--quiet"],
                             capture_output=True, text=True, env=plugin_env)
    assert unknown.returncode != 0 and "No scorer called 'right-first'" in unknown.stderr
    assert len(unknown.stderr.strip().splitlines()) == 1


def test_an_outside_family_trains_and_evaluates_through_its_entry_point(plugin_env, tiny_data,
                                                                        fold0, tmp_path):
    listed = subprocess.run(LFID + ["models"], capture_output=True, text=True, env=plugin_env)
    assert listed.returncode == 0, listed.stderr
    row = next(line for line in listed.stdout.splitlines() if line.startswith("tiny-mlp"))
    assert row.split() == ["tiny-mlp", "image", "lfid-tinyplug", "0.1", "(entry", "point",
                           "tiny)"]
    assert "vit" in listed.stdout  # lfid's own families stay
    # The broken package: one line, the others still load.
    warning = [l for l in listed.stderr.splitlines() if "lfid_brokenplug" in l]
    assert len(warning) == 1 and warning[0].startswith("lfid: warning: the model plugin 'broken'")
    assert "this package is broken" in warning[0]

    run = tmp_path / "run"
    trained = subprocess.run(LFID + ["train", "--model", "tiny-mlp", "--train-data",
                                     str(tiny_data["train"]), "--max-steps", "3",
                                     "--batch-size", "8", "--out", str(run), "--quiet"],
                             capture_output=True, text=True, env=plugin_env)
    assert trained.returncode == 0, trained.stderr
    config = json.loads((run / "config.json").read_text())  # the family's own recipe settings
    assert (config["lr"], config["warmup"], config["batch_size"]) == (0.02, 0.0, 8)
    tasks = ",".join(fold0.test[:2])
    scored = subprocess.run(LFID + ["evaluate", "--run", str(run), "--task-ids", tasks,
                                    "--candidates", "20", "--out", str(tmp_path / "eval"),
                                    "--quiet"], capture_output=True, text=True, env=plugin_env)
    assert scored.returncode == 0, scored.stderr
    assert "tiny-mlp:run on ball_within_template fold 0" in scored.stdout


@pytest.mark.parametrize("defaults, message", [
    ({"gpu": {"lr": 1.0}}, "its keys are recipes"),
    ({"cpu": {"learning_rate": 1.0}}, "sets learning_rate, not fields of a training run"),
    ({"cpu": {"model": "vit"}}, "sets model, not fields"),
])
def test_a_familys_training_defaults_are_checked_when_it_registers(defaults, message):
    from lfid.models import register_model

    with pytest.raises(LfidError, match=message):
        register_model("test-defaults-" + message[:4], train_defaults=defaults)(lambda: None)


def test_lfids_families_bring_their_own_recipe_settings():
    from lfid.models.dqn import PHYRE_DQN_RECIPE
    from lfid.recipes import preset_config

    dqn = preset_config("paper", train_data="d", model="dqn")
    assert {k: getattr(dqn, k) for k in PHYRE_DQN_RECIPE} == PHYRE_DQN_RECIPE
    assert preset_config("cpu", train_data="d", model="dqn").max_steps == 3000  # the recipe's
    video = preset_config("cpu", train_data="d", model="video-resnet")
    assert video.max_steps == 1500 and video.channels_last  # the measured lever
    assert preset_config("cpu", train_data="d", model="pixel-resnet").channels_last
    assert not preset_config("paper", train_data="d", model="pixel-resnet").channels_last
    assert not preset_config("cpu", train_data="d", model="dqn").channels_last  # not measured to pay
    tsf = preset_config("paper", train_data="d", model="timesformer", batch_size=16)
    assert tsf.grad_checkpointing and tsf.micro_batch == 16  # never above the batch


def test_a_family_whose_models_miss_the_contract_is_refused_when_built():
    import torch.nn as nn

    from lfid.models import build_model, register_model

    class NoSize(nn.Module):
        input_kind = "image"

        def forward(self, images):
            return images.mean((1, 2, 3))

    class OtherKind(NoSize):
        image_size = 64
        input_kind = "audio"

    register_model("test-contract-nosize")(lambda: NoSize())
    register_model("test-contract-kind")(lambda: OtherKind())
    with pytest.raises(LfidError, match="built a NoSize without image_size"):
        build_model("test-contract-nosize")
    with pytest.raises(LfidError, match="input_kind 'audio'; it must be one of image, clip, scene"):
        build_model("test-contract-kind")
