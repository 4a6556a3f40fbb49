"""Every registered model at CPU size, timm models by name, pretrained loading."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from lfid.errors import LfidError
from lfid.models import build_model, list_models, rebuild


def _check_forward_backward(model, x):
    logits = model(x)
    assert logits.shape == (x.shape[0],)
    assert torch.isfinite(logits).all()
    if hasattr(model, "objective"):  # ad: trained on true clips, scored from first frames
        clips = torch.rand(x.shape[0], 4, 3, x.shape[-1], x.shape[-1])
        model.objective(clips, torch.ones(x.shape[0]), 0)["loss"].backward()
    else:
        logits.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing, f"parameters without a gradient: {missing[:5]}"


CLASSIFIERS = [n for n in list_models() if n != "predrnn"]  # predrnn: tests/test_predrnn.py


@pytest.mark.parametrize("name", CLASSIFIERS)
def test_every_registered_classifier_at_cpu_size(name):
    torch.manual_seed(0)
    model = build_model(name, preset="cpu")
    assert model.lfid_config == {"name": name, "preset": "cpu"}
    size = model.image_size
    reads = getattr(model, "scoring_input", model.input_kind)  # ad: first frames -> own clip
    shape = (2, 3, size, size) if reads == "image" else (2, 4, 3, size, size)
    _check_forward_backward(model, torch.rand(*shape))


def test_the_paper_three_are_registered():
    assert {"vit", "swin", "beit"} <= set(list_models())


def test_any_timm_model_by_name():
    model = build_model("timm:resnet10t", image_size=64)
    _check_forward_backward(model, torch.rand(2, 3, 64, 64))
    with pytest.raises(LfidError, match="timm has no model"):
        build_model("timm:not_a_model")


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(LfidError, match="choose one of ad, beit, predrnn, swin, timesformer, vit"):
        build_model("resnet")


def test_rebuild_from_stored_config():
    model = build_model("swin", preset="cpu")
    twin = rebuild(model.lfid_config)
    assert [n for n, _ in twin.named_parameters()] == [n for n, _ in model.named_parameters()]


def test_pretrained_weights_from_a_local_file(tmp_path):
    """An ImageNet-style checkpoint (1000-class head) of the same architecture,
    written here: every backbone weight is loaded, the head is new."""
    import timm

    from lfid.models.classifiers import CPU_ARCHITECTURES, PAPER_TIMM_NAMES

    source = timm.create_model(PAPER_TIMM_NAMES["vit"], num_classes=1000, **CPU_ARCHITECTURES["vit"])
    torch.save(source.state_dict(), tmp_path / "weights.pth")
    for pretrained in (tmp_path / "weights.pth", tmp_path):  # a file, and a folder holding it
        model = build_model("vit", preset="cpu", pretrained=str(pretrained))
        loaded = model.backbone.state_dict()
        for key, value in source.state_dict().items():
            if key.startswith("head."):
                assert loaded[key].shape[0] == 1
            else:
                torch.testing.assert_close(loaded[key], value)


def test_pretrained_errors_are_clear(tmp_path):
    with pytest.raises(LfidError, match="does not exist"):
        build_model("vit", preset="cpu", pretrained=str(tmp_path / "missing.pth"))
    with pytest.raises(LfidError, match="holds no .safetensors"):
        build_model("vit", preset="cpu", pretrained=str(tmp_path))
    other = build_model("beit", preset="cpu")
    torch.save(other.backbone.state_dict(), tmp_path / "beit.pth")
    with pytest.raises(LfidError, match="do not fit"):
        build_model("vit", preset="cpu", pretrained=str(tmp_path / "beit.pth"))
    # Offline (as on these machines, made immediate here): the hub path fails
    # with a sentence that says how to pass a file instead.
    code = ("from lfid.errors import LfidError\nfrom lfid.models import build_model\n"
            "try:\n    build_model('vit', preset='cpu', pretrained='hub')\n"
            "except LfidError as error:\n    print(error)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, HF_HUB_OFFLINE="1"), timeout=120)
    assert "pass --pretrained PATH" in done.stdout


@pytest.mark.parametrize("frames", [1, 2, 8])
def test_timesformer_takes_1_2_4_8_frames(frames):
    model = build_model("timesformer", preset="cpu", num_frames=4)
    assert model(torch.rand(2, frames, 3, 64, 64)).shape == (2,)
    with pytest.raises(LfidError, match="1, 2, 4 or 8 frames"):
        build_model("timesformer", num_frames=3)


def test_timesformer_pretrained_from_a_local_folder(tmp_path):
    """A folder in the layout of the Kinetics checkpoint (save_pretrained),
    with a 600-class head, made here: the body loads, the head is new."""
    from transformers import TimesformerConfig, TimesformerForVideoClassification

    from lfid.models.timesformer import CPU_ARCHITECTURE

    source = TimesformerForVideoClassification(TimesformerConfig(
        num_labels=600, num_frames=4, attention_type="divided_space_time", **CPU_ARCHITECTURE))
    source.save_pretrained(tmp_path)
    model = build_model("timesformer", preset="cpu", num_frames=4, pretrained=str(tmp_path))
    loaded = model.network.state_dict()
    for key, value in source.state_dict().items():
        if key.startswith("classifier."):
            assert loaded[key].shape[0] == 1
        else:
            torch.testing.assert_close(loaded[key], value)
    with pytest.raises(LfidError, match="does not exist"):
        build_model("timesformer", pretrained=str(tmp_path / "missing"))
