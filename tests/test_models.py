"""Every registered model at CPU size, timm models by name, pretrained loading."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from lfid.errors import LfidError
from lfid.models import build_model, list_models, rebuild
from lfid.models.registry import scoring_input


def _check_forward_backward(model, x):
    logits = model(x)
    assert logits.shape == (len(x),)
    assert torch.isfinite(logits).all()
    if hasattr(model, "objective"):  # ad: trained on true clips, scored from first frames
        clips = torch.rand(x.shape[0], 4, 3, x.shape[-1], x.shape[-1])
        model.objective(clips, torch.ones(x.shape[0]), 0.0)["loss"].backward()
    else:
        logits.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing, f"parameters without a gradient: {missing[:5]}"


CLASSIFIERS = [n for n in list_models() if n != "predrnn"]  # predrnn: tests/test_predrnn.py


# Paper-size networks from random init (a base ViT or TimeSformer: 86-121M
# parameters) cost seconds each to build; the tests that only read them share
# one of each.
@pytest.fixture(scope="module")
def paper_vit():
    return build_model("vit", preset="paper", pretrained=None).eval()


@pytest.fixture(scope="module")
def paper_timesformer():
    return build_model("timesformer", preset="paper", num_frames=4, pretrained=None).eval()


@pytest.mark.parametrize("name", CLASSIFIERS)
def test_every_registered_classifier_at_cpu_size(name):
    torch.manual_seed(0)
    model = build_model(name, preset="cpu")
    assert {"name": name, "preset": "cpu"}.items() <= model.lfid_config.items()
    twin = rebuild(model.lfid_config)  # what a checkpoint is loaded into
    assert {k: v.shape for k, v in twin.state_dict().items()} == \
        {k: v.shape for k, v in model.state_dict().items()}
    size = model.image_size
    reads = scoring_input(name, model.input_kind)  # ad: first frames -> own clip
    if reads == "scene":  # dqn: colour indices and actions
        from lfid.data.dataset import SceneActions

        x = SceneActions(torch.randint(0, 7, (2, size, size), dtype=torch.uint8), torch.rand(2, 3))
    else:
        x = torch.rand(*((2, 3, size, size) if reads == "image" else (2, 4, 3, size, size)))
    _check_forward_backward(model, x)


def test_the_paper_three_are_registered():
    assert {"vit", "swin", "beit"} <= set(list_models())


def test_any_timm_model_by_name():
    model = build_model("timm:resnet10t", image_size=64)
    _check_forward_backward(model, torch.rand(2, 3, 64, 64))
    with pytest.raises(LfidError, match="timm has no model"):
        build_model("timm:not_a_model")


@pytest.mark.parametrize("name", ["timm:resnet18", "timm:vit_tiny_patch16_224"])
def test_timm_models_take_both_presets(name):
    """A CNN (no img_size argument) and a transformer, neither registered:
    cpu is 64 px and random, paper 224 px and normalised like its weights."""
    cpu = build_model(name, preset="cpu")
    assert cpu.image_size == 64 and cpu.normalize.stats() == ((0.0,) * 3, (1.0,) * 3)
    _check_forward_backward(cpu, torch.rand(2, 3, 64, 64))
    paper = build_model(name, preset="paper", pretrained=None)
    assert paper.image_size == 224
    mean, std = paper.normalize.stats()
    assert mean == pytest.approx(paper.backbone.pretrained_cfg["mean"])
    assert std == pytest.approx(paper.backbone.pretrained_cfg["std"])


def test_paper_weights_are_pinned_and_normalised_their_way(paper_vit, paper_timesformer):
    from lfid.models.classifiers import PAPER_TIMM_NAMES

    assert PAPER_TIMM_NAMES == {"vit": "vit_base_patch16_224.augreg_in21k_ft_in1k",
                                "swin": "swin_base_patch4_window7_224.ms_in22k_ft_in1k",
                                "beit": "beit_base_patch16_224.in22k_ft_in22k_in1k"}
    vit = paper_vit
    assert vit.backbone.pretrained_cfg["tag"] == "augreg_in21k_ft_in1k"
    assert vit.normalize.stats() == ((0.5,) * 3, (0.5,) * 3)
    x = torch.rand(1, 3, 224, 224)
    with torch.no_grad():  # the model normalises itself: [0, 1] in, (x - mean) / std to the
        # backbone, rows flipped upright first (tests/test_models.py::test_pretrained_models_see_the_scene_upright)
        torch.testing.assert_close(vit(x), vit.backbone((x.flip(-2) - 0.5) / 0.5).squeeze(-1))
    swin = build_model("swin", preset="paper", pretrained=None)
    assert swin.normalize.stats()[0] == pytest.approx((0.485, 0.456, 0.406))
    tsf = paper_timesformer
    assert tsf.normalize.stats()[0] == pytest.approx((0.45,) * 3)
    assert tsf.normalize.stats()[1] == pytest.approx((0.225,) * 3)
    assert tsf.sequence_frames == 8


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(LfidError, match="choose one of ad, beit, dqn, pixel-resnet, predrnn, swin, timesformer, video-resnet, vit"):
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


@pytest.mark.parametrize("frames", [1, 2, 4, 8])
def test_timesformer_pads_1_2_4_8_frames_to_its_sequence(frames):
    """An 8-frame network takes every clip length; a shorter clip is the same
    as that clip padded with its last frame (the paper's input)."""
    torch.manual_seed(0)
    model = build_model("timesformer", preset="cpu", num_frames=frames, sequence_frames=8).eval()
    clip = torch.rand(2, frames, 3, 64, 64)
    padded = torch.cat([clip] + [clip[:, -1:]] * (8 - frames), dim=1)
    with torch.no_grad():
        torch.testing.assert_close(model(clip), model(padded))
    with pytest.raises(LfidError, match="1, 2, 4 or 8 frames"):
        build_model("timesformer", num_frames=3)


def _tiny_kinetics_folder(folder, frames=8):
    """A folder in the layout of the Kinetics checkpoint (save_pretrained),
    8 frames and a 600-class head, tiny and random: made here."""
    from transformers import TimesformerConfig, TimesformerForVideoClassification

    from lfid.models.timesformer import CPU_ARCHITECTURE

    torch.manual_seed(1)
    source = TimesformerForVideoClassification(TimesformerConfig(
        num_labels=600, num_frames=frames, attention_type="divided_space_time",
        **CPU_ARCHITECTURE))
    source.save_pretrained(folder)
    return source.state_dict()


@pytest.mark.parametrize("frames", [1, 2, 4, "ad"])
def test_timesformer_keeps_every_pretrained_tensor_at_any_frame_count(tmp_path, frames):
    """Built for 1, 2, 4 frames or as AD's classifier from an 8-frame
    checkpoint, every tensor but the new head equals the saved one (the time
    embeddings (1, 8, D) included: they are not re-initialised)."""
    saved = _tiny_kinetics_folder(tmp_path)
    if frames == "ad":
        model = build_model("ad", preset="cpu", classifier_pretrained=str(tmp_path))
        network = model.classifier.network
    else:
        model = build_model("timesformer", preset="cpu", num_frames=frames,
                            pretrained=str(tmp_path))
        network = model.network
    assert network.config.num_frames == 8
    loaded = network.state_dict()
    assert set(loaded) == set(saved)
    for key, value in saved.items():
        if key.startswith("classifier."):
            assert loaded[key].shape[0] == 1
        else:
            assert torch.equal(loaded[key], value), key
    # A rebuild (random init, then the checkpoint's state) has the same shapes
    # without the folder.
    twin = rebuild(model.lfid_config)
    assert {k: v.shape for k, v in twin.state_dict().items()} == \
        {k: v.shape for k, v in model.state_dict().items()}


def test_timesformer_pretrained_errors(tmp_path):
    with pytest.raises(LfidError, match="does not exist"):
        build_model("timesformer", pretrained=str(tmp_path / "missing"))
    _tiny_kinetics_folder(tmp_path)
    with pytest.raises(LfidError, match="sequence_frames 8, not 4"):
        build_model("timesformer", preset="cpu", pretrained=str(tmp_path), sequence_frames=4)


def test_rebuilding_a_paper_ad_model_never_touches_the_network():
    """rebuild clears every weights source (pretrained, classifier_pretrained):
    the checkpoint's state dict replaces them, so scoring works offline."""
    code = ("from lfid.models import rebuild\n"
            "m = rebuild({'name': 'ad', 'preset': 'paper', 'pretrained': '/no/such/predrnn/run',"
            " 'classifier_pretrained': 'default'})\n"
            "print('built', m.classifier.sequence_frames, m.image_size)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, HF_HUB_OFFLINE="1"), timeout=300)
    assert "built 8 224" in done.stdout, done.stderr[-1500:]


def _backbone_input(model, x, network):
    """What ``network`` (a submodule of ``model``) is given when ``model`` reads x."""
    seen = {}

    def keep(module, args, kwargs):
        seen["x"] = (args[0] if args else kwargs["pixel_values"]).detach()

    handle = network.register_forward_pre_hook(keep, with_kwargs=True)
    try:
        with torch.no_grad():
            model.eval()(x)
    finally:
        handle.remove()
    mean, std = model.normalize.stats()
    return seen["x"] * torch.tensor(std).view(3, 1, 1) + torch.tensor(mean).view(3, 1, 1)


def _red_rows(image: torch.Tensor) -> torch.Tensor:
    """Row indices of the red ball's pixels in one RGB image (3, H, W) in [0, 1]."""
    from lfid.sim.frames import PALETTE_FLOAT

    red = torch.tensor(PALETTE_FLOAT[1], dtype=image.dtype).view(3, 1, 1)
    return torch.nonzero(((image - red).abs() < 1e-3).all(0))[:, 0]


def test_pretrained_models_see_the_scene_upright(pool, fold0, paper_vit, paper_timesformer):
    """A ball placed low in the scene (y = 0.1 of the height) is drawn in the
    stored frame's low rows (phyre's row 0 is the bottom). A model on
    pretrained weights (the paper preset) sees it in the bottom rows of its
    input, as photographs and videos have the ground; a rebuild keeps that;
    a cpu model from random init keeps the stored order."""
    from lfid.data.dataset import frames_to_tensor
    from lfid.sim.frames import downsample
    from lfid.tasks import standard_actions

    task = next(t for t in fold0.test if t.startswith("00000"))
    actions = standard_actions(2000)
    low = actions[(actions[:, 1] < 0.15) & (actions[:, 2] < 0.3)]
    first = pool.first_frames([task] * len(low), low)
    frame = first.frames[int(np.flatnonzero(first.valid)[0])]
    image = frames_to_tensor(downsample(frame[None, None], 224))[:, 0]   # (1, 3, 224, 224)
    assert _red_rows(image[0]).float().mean() < 56          # stored: near row 0
    for model in (paper_vit, rebuild(paper_vit.lfid_config)):
        seen = _backbone_input(model, image, model.backbone)[0]
        assert _red_rows(seen).float().mean() > 224 - 56     # upright: near the bottom row
    tsf = paper_timesformer
    seen = _backbone_input(tsf, image[:, None].expand(-1, 4, -1, -1, -1), tsf.network)[0, 0]
    assert _red_rows(seen).float().mean() > 224 - 56
    small = frames_to_tensor(downsample(frame[None, None], 64))[:, 0]
    cpu = build_model("vit", preset="cpu")
    assert _red_rows(_backbone_input(cpu, small, cpu.backbone)[0]).float().mean() < 16
    assert "upright" not in cpu.lfid_config  # cpu configs (and fingerprints) as they were
