"""Approximate dynamics: PredRNN-v2 into TimeSformer, serial and parallel."""

from __future__ import annotations

import pytest
import torch

from lfid.evaluate import EvalConfig, evaluate
from lfid.models import build_model
from lfid.scoring import ModelScorer
from lfid.train import TrainConfig, load_checkpoint, train


def _config(tiny_data, model, model_config, **kwargs):
    base = dict(train_data=str(tiny_data["train"]), dev_data=str(tiny_data["dev"]),
                test_data=str(tiny_data["dev"]), model=model,
                model_config={"preset": "cpu", **model_config}, input="clip", num_frames=4,
                max_steps=4, batch_size=8, lr=1e-3, lr_min=1e-4, log_every=2)
    return TrainConfig(**{**base, **kwargs})


def _weights(path, prefix):
    state = load_checkpoint(path / "checkpoints" / "last.pt")["model"]
    return {k: v for k, v in state.items() if k.startswith(prefix)}


def test_serial_schedule_keeps_the_predictor_fixed(tiny_data, tmp_path):
    first = train(_config(tiny_data, "predrnn", {}), tmp_path / "predrnn", progress=False)
    assert set(first["test"]) >= {"dynamics", "decoupling", "loss"}
    second = train(_config(tiny_data, "ad", {"pretrained": str(tmp_path / "predrnn"),
                                             "freeze_predictor": True}),
                   tmp_path / "ad", progress=False)
    predictor = _weights(tmp_path / "predrnn", "predictor.")
    inside = _weights(tmp_path / "ad", "predictor.")
    assert predictor.keys() == inside.keys() and predictor
    assert all(torch.equal(predictor[k], inside[k]) for k in predictor)
    assert {"bce", "dynamics", "accuracy"} <= set(second["test"])  # Table 3's two losses


def test_serial_ad_takes_its_predictor_from_an_exported_folder(tiny_data, tmp_path):
    from lfid.export import export_run

    train(_config(tiny_data, "predrnn", {}, max_steps=2), tmp_path / "predrnn", progress=False)
    shared = export_run(tmp_path / "predrnn", tmp_path / "shared")
    ad = build_model("ad", preset="cpu", pretrained=str(shared), freeze_predictor=True)
    predictor = _weights(tmp_path / "predrnn", "predictor.")
    inside = {f"predictor.{k}": v for k, v in ad.predictor.state_dict().items()}
    assert predictor.keys() == inside.keys() and predictor
    assert all(torch.equal(predictor[k], inside[k]) for k in predictor)


def test_parallel_schedule_updates_both_networks(tiny_data, tmp_path):
    config = _config(tiny_data, "ad", {})
    train(config, tmp_path, progress=False)
    torch.manual_seed(config.seed)  # the loop seeds before it builds the model
    initial = build_model("ad", preset="cpu").state_dict()
    trained = load_checkpoint(tmp_path / "checkpoints" / "last.pt")["model"]
    for prefix in ("predictor.", "classifier."):
        changed = [k for k in trained if k.startswith(prefix) and not torch.equal(trained[k], initial[k])]
        assert changed, f"nothing under {prefix} was updated"


def test_both_schedules_use_reverse_scheduled_sampling():
    """Parallel AD trains its predictor with RSS too: early in the run some
    inputs are true frames (the dynamics loss differs from the autoregressive
    one); past the window it predicts from its own frames, as when scored."""
    torch.manual_seed(0)
    model = build_model("ad", preset="cpu")
    clips, labels = torch.rand(16, 4, 3, 64, 64), torch.ones(16)
    model.eval()
    with torch.no_grad():
        autoregressive = model.objective(clips, labels, 0.0)["dynamics"]
    model.train()
    with torch.no_grad():
        late = model.objective(clips, labels, 1.0)["dynamics"]
        early = model.objective(clips, labels, 0.0)["dynamics"]
    torch.testing.assert_close(late, autoregressive)
    assert not torch.isclose(early, autoregressive), "no true frame was fed early in the run"


def test_ad_scorer_needs_only_first_frames(tiny_data, pool, cache_dir, tmp_path, fold0):
    train(_config(tiny_data, "predrnn", {}, max_steps=2), tmp_path / "predrnn", progress=False)
    train(_config(tiny_data, "ad", {"pretrained": str(tmp_path / "predrnn"),
                                    "freeze_predictor": True}), tmp_path / "run", progress=False)
    scorer = ModelScorer(tmp_path / "run")  # a serial run rebuilds from its checkpoint alone
    assert scorer.needs == "first_frames"
    tasks = tuple(t for t in fold0.test if t.startswith("00002"))[:1]
    results = evaluate(scorer, EvalConfig(candidates=50, tasks=tasks), pool,
                       tmp_path / "eval", progress=False)
    assert results["scorer_needs"] == "first_frames"
    # Scored from first frames: invalid candidates are known without a
    # rollout, so at most a round's lookahead is simulated past the attempts.
    row = results["tasks"][tasks[0]]
    assert row["attempts"] <= row["simulations"] <= row["attempts"] + EvalConfig().lookahead


def test_freezing_needs_a_trained_predictor(tiny_data):
    from lfid.errors import LfidError

    with pytest.raises(LfidError, match="needs a trained predictor"):
        _config(tiny_data, "ad", {"freeze_predictor": True})


def test_prediction_strip_png(tiny_data, tmp_path):
    from lfid.report.samples import write_prediction_strip

    train(_config(tiny_data, "predrnn", {}, max_steps=2), tmp_path / "run", progress=False)
    path = write_prediction_strip(tmp_path / "run", tiny_data["dev"], tmp_path / "strip.png", rows=2)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5_000


def test_ad_at_another_size_takes_a_predictor_of_that_size(tmp_path):
    """``image_size`` sets both networks' frames: a 32 px AD builds a 32 px
    PredRNN and classifier and scores 32 px first frames; a serial one loads
    a 32 px predrnn run's predictor weights."""
    from lfid.checkpoints import save_checkpoint

    ad = build_model("ad", preset="cpu", image_size=32, classifier="video-resnet",
                     classifier_config={"stem": "deep"})
    assert ad.image_size == ad.predictor.image_size == 32
    assert ad(torch.rand(2, 3, 32, 32)).shape == (2,)  # first frames (B, 3, H, W)
    run = tmp_path / "predrnn-32"
    torch.manual_seed(1)
    predictor = build_model("predrnn", preset="cpu", image_size=32)
    (run / "checkpoints").mkdir(parents=True)
    save_checkpoint(run / "checkpoints" / "last.pt",
                    {"model": predictor.state_dict(), "model_config": predictor.lfid_config})
    serial = build_model("ad", preset="cpu", image_size=32, pretrained=str(run))
    assert serial.image_size == 32
    inside = {f"predictor.{k}": v for k, v in serial.predictor.state_dict().items()}
    assert all(torch.equal(v, inside[k]) for k, v in predictor.state_dict().items())
