"""The cpu scale's video CNN (``video-resnet``): GD on clips and AD's classifier."""

from __future__ import annotations

import torch

from lfid.experiment.plan import train_config
from lfid.experiment.spec import SCALES, Cell
from lfid.models import build_model, rebuild
from lfid.scoring import ModelScorer
from lfid.train import TrainConfig, load_checkpoint, train


def test_it_reads_frames_in_order_and_takes_any_clip_length():
    """The temporal convolution knows which frame came first (a reversed clip
    scores otherwise), and a 1-frame clip passes through it."""
    torch.manual_seed(0)
    model = build_model("video-resnet", preset="cpu").eval()
    clips = torch.rand(3, 4, 3, 64, 64)
    with torch.no_grad():
        forward, backward = model(clips), model(clips.flip(1))
        assert not torch.allclose(forward, backward, atol=1e-4)
        assert model(clips[:, :1]).shape == (3,)
        # The frames share one trunk: frame t of a clip is embedded as that image alone.
        alone = model.trunk.forward_features(clips[:, 2])
        inside = model.trunk.forward_features(clips.flatten(0, 1)).view(3, 4, *alone.shape[1:])[:, 2]
        torch.testing.assert_close(alone, inside)


def test_gd_trains_from_the_cli_and_its_checkpoint_scores_the_same(tiny_data, tmp_path, capsys):
    from lfid.cli import main

    out = tmp_path / "run"
    assert main(["train", "--model", "video-resnet", "--input", "clip", "--num-frames", "4",
                 "--train-data", str(tiny_data["train"]), "--max-steps", "3", "--batch-size",
                 "8", "--quiet", "--out", str(out)]) == 0, capsys.readouterr().err[-2000:]
    state = load_checkpoint(out / "checkpoints" / "last.pt")
    assert state["model_config"]["name"] == "video-resnet"
    assert state["model_config"]["num_frames"] == 4
    twin = rebuild(state["model_config"])
    twin.load_state_dict(state["model"])
    scorer = ModelScorer(out)
    assert scorer.needs == "rollouts" and scorer.max_frames == 4
    clips = torch.rand(2, 4, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(scorer.model.eval()(clips), twin.eval()(clips))
    initial = build_model("video-resnet", preset="cpu", num_frames=4).state_dict()
    assert any(not torch.equal(state["model"][k], initial[k]) for k in initial)


def test_ad_puts_the_video_cnn_on_its_predictions(tiny_data, tmp_path):
    config = TrainConfig(train_data=str(tiny_data["train"]), test_data=str(tiny_data["dev"]),
                         model="ad", model_config={"preset": "cpu", "classifier": "video-resnet"},
                         input="clip", num_frames=4, max_steps=3, batch_size=8, lr=1e-3)
    summary = train(config, tmp_path, progress=False)
    assert {"bce", "dynamics"} <= set(summary["test"])
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    model = rebuild(state["model_config"])
    model.load_state_dict(state["model"])
    assert type(model.classifier).__name__ == "VideoResNet"
    torch.manual_seed(config.seed)  # the loop seeds before it builds the model
    initial = build_model("ad", preset="cpu", classifier="video-resnet").state_dict()
    for prefix in ("predictor.", "classifier."):
        assert any(not torch.equal(state["model"][k], initial[k])
                   for k in initial if k.startswith(prefix)), f"nothing under {prefix} changed"
    first = torch.rand(2, 3, 64, 64)
    with torch.no_grad():  # scored from first frames, as every AD model
        assert torch.isfinite(model.eval()(first)).all()


def test_an_experiment_cell_gives_the_video_cnn_its_frames(tmp_path):
    cell = Cell(id="gd8-cnn", label="video CNN, 8 frames", model="video-resnet", input="clip",
                num_frames=8)
    config = train_config(SCALES["cpu"], cell, tmp_path / "train", tmp_path / "test", None)
    assert config.model_config == {"preset": "cpu", "num_frames": 8}
    assert config.num_frames == 8 and config.input == "clip"
    assert build_model("video-resnet", **config.model_config).lfid_config["num_frames"] == 8


def test_the_deep_stem_is_timms_and_survives_a_checkpoint():
    """stem="deep": three 3x3 convolutions ending at the first stage's width
    (no 64-wide 7x7, no projection into layer1), recorded for the rebuild;
    the default keeps the wide stem and records nothing new."""
    for family, inputs in (("video-resnet", torch.rand(2, 3, 3, 32, 32)),
                           ("pixel-resnet", torch.rand(2, 3, 32, 32))):
        deep = build_model(family, preset="cpu", image_size=32, stem="deep")
        wide = build_model(family, preset="cpu", image_size=32)
        kernels = [m.kernel_size for m in deep.trunk.conv1.modules()
                   if isinstance(m, torch.nn.Conv2d)]
        assert kernels == [(3, 3)] * 3 and deep.trunk.conv1[-1].out_channels == 16
        assert deep.trunk.layer1[0].downsample is None
        assert wide.trunk.conv1.kernel_size == (7, 7) and wide.trunk.conv1.out_channels == 64
        assert deep.resolved_config["stem"] == "deep" and "stem" not in wide.resolved_config
        assert deep.lfid_config["stem"] == "deep"  # what a checkpoint is loaded into
        twin = rebuild(deep.lfid_config)
        twin.load_state_dict(deep.state_dict())
        with torch.no_grad():
            torch.testing.assert_close(twin.eval()(inputs), deep.eval()(inputs))
