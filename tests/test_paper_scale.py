"""The paper preset runs on CPU, in pieces: the real paper architectures
(ViT-B/16 at 224 px, TimeSformer-base 8 x 224, PredRNN-v2 4 x 224 into
TimeSformer) through status cache -> data -> 2 training steps -> evaluation
of 2 tasks x 20 candidates, from local random-weight files standing in for
the hub (these machines cannot download weights).

Slow (minutes on 2 cores): ``make test-slow`` runs it, ``make test`` does not. The quick
suite keeps every stage at the cpu preset (tests/test_experiment.py), the paper presets'
configs and plans (tests/test_plan.py, tests/test_models.py) and the weights' loading code
from local files (tests/test_models.py).
"""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from lfid.experiment import RECORD, SCALES, experiment_from_dict, run_experiment
from lfid.experiment.options import ExperimentOptions

pytestmark = pytest.mark.slow

# The paper scale cut to 2 train and 2 test tasks of two easy templates, 200
# standard actions per task, 20 candidates: everything else is the paper's
# (224 px, the paper data presets, the paper models and recipe).
PAPER_PIECE = replace(SCALES["paper"], templates=("00000", "00002"), train_tasks=2, test_tasks=2,
                      candidates=20, num_actions=200, test_samples=2, folds=None)
STEPS = {"paper": {"max_steps": 2, "batch_size": 2}}
EXPERIMENT = {
    "name": "paper-piece", "title": "The paper preset on CPU", "setups": ["within"], "folds": [0],
    "cells": [
        {"id": "vit", "label": "ViT-B/16 (LfI)", "published": "ViT", "model": "vit",
         "train": STEPS},
        {"id": "gd-nf4", "label": "TimeSformer, 4 simulator frames",
         "published": "TimeSformer, 4 simulator frames", "model": "timesformer", "input": "clip",
         "num_frames": 4, "train": STEPS},
        {"id": "ad-parallel", "label": "PredRNN + TimeSformer, parallel",
         "published": "PredRNN + TimeSformer, parallel", "model": "ad", "input": "clip",
         "num_frames": 4, "train": STEPS},
    ],
}


@pytest.fixture(scope="module")
def local_weights(tmp_path_factory):
    """What the hub would give, random and saved here: an ImageNet-style ViT-B
    file (1000-class head) and a Kinetics-style TimeSformer-base folder
    (8 frames, 600-class head)."""
    import timm
    from transformers import TimesformerConfig, TimesformerForVideoClassification

    from lfid.models.classifiers import PAPER_TIMM_NAMES

    root = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    vit = timm.create_model(PAPER_TIMM_NAMES["vit"], pretrained=False, num_classes=1000)
    torch.save(vit.state_dict(), root / "vit_base.pth")
    video = TimesformerForVideoClassification(TimesformerConfig(num_labels=600, num_frames=8))
    video.save_pretrained(root / "timesformer-k600")
    return {"vit": str(root / "vit_base.pth"), "timesformer": str(root / "timesformer-k600"),
            "state": {"vit": vit.state_dict(), "timesformer": video.state_dict()}}


def test_the_paper_preset_runs_end_to_end_on_cpu(tmp_path, pool, cache_dir, local_weights):
    experiment = experiment_from_dict(EXPERIMENT, "paper-piece.yaml")
    sources = {k: v for k, v in local_weights.items() if k != "state"}
    folder, stages = run_experiment(experiment, PAPER_PIECE, tmp_path / "home", cache_dir, pool,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status",
                                                      pretrained=sources))
    assert [s for s, _ in stages].count("train") == 3
    rows = {r["cell"]: r for r in json.loads((folder / RECORD).read_text())["records"]}
    for cell in ("vit", "gd-nf4", "ad-parallel"):
        row = rows[cell]
        assert row["resolution"] == 224
        assert row["eval"]["num_tasks"] == 2 and row["eval"]["candidates"] == 20
        summary = json.loads((tmp_path / row["run"] / "summary.json").read_text())
        assert summary["steps"] == 2 and not summary["interrupted"]
        config = json.loads((tmp_path / row["run"] / "config.json").read_text())
        assert config["grad_clip"] is None and config["lr"] == 1e-4  # the paper's recipe
        manifest = json.loads((tmp_path / row["train_data"] / "manifest.json").read_text())
        assert manifest["config"]["split"] == "train+dev"
    # The paper architectures, from the local files, at the paper's sizes.
    from lfid.runs import load_model

    vit, _ = load_model(tmp_path / rows["vit"]["run"])
    assert sum(p.numel() for p in vit.parameters()) > 85e6
    assert vit.normalize.stats()[0] == pytest.approx((0.5,) * 3)
    gd, gd_config = load_model(tmp_path / rows["gd-nf4"]["run"])
    assert gd.sequence_frames == 8 and gd.image_size == 224
    assert gd_config.grad_checkpointing and gd_config.micro_batch == 2
    ad, _ = load_model(tmp_path / rows["ad-parallel"]["run"])
    assert ad.classifier.sequence_frames == 8 and ad.predictor.hidden == 224
    assert len(ad.predictor.cells) == 4
    # The evaluations are fingerprinted in fp32.
    results = json.loads((tmp_path / rows["gd-nf4"]["eval"]["folder"] / "results.json").read_text())
    assert results["scorer"]["precision"] == "fp32"
