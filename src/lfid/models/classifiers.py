"""LfI image classifiers: timm's ViT, Swin and BEiT (the paper's three), and
any other timm model, with one logit for P(success | first frame).

Presets: ``paper`` is the published architecture at 224 px with ImageNet
weights, inputs normalised with those weights' own mean and std (timm's
pretrained config); ``cpu`` is the same family at 64 px with tiny widths and
depths and random weights, for tests, CI and the demo. ``timm:<name>`` takes
the same two presets for any timm model.

The paper's weights are pinned by tag: timm's default tag for a bare name has
changed since 2022 (``vit_base_patch16_224`` now means augreg2), so a bare
name would not rebuild the paper's numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn

from lfid.errors import LfidError
from lfid.models.normalize import normalizer, resolve_upright, upright_config
from lfid.models.registry import register_model, register_prefix
from lfid.models.schema import (IMAGE_SIZE, INT, INTS, PRESET, Option, flag, integer, integers,
                                number, weights_source)

PAPER_TIMM_NAMES = {
    "vit": "vit_base_patch16_224.augreg_in21k_ft_in1k",
    "swin": "swin_base_patch4_window7_224.ms_in22k_ft_in1k",
    "beit": "beit_base_patch16_224.in22k_ft_in22k_in1k",
}
PRESET_IMAGE_SIZE = {"paper": 224, "cpu": 64}
# Tiny versions of the same families, 64 px, built with timm's own arguments.
CPU_ARCHITECTURES = {
    "vit": dict(img_size=64, patch_size=8, embed_dim=64, depth=2, num_heads=2),
    "swin": dict(img_size=64, patch_size=4, window_size=4, embed_dim=32, depths=(1, 1),
                 num_heads=(2, 4)),
    "beit": dict(img_size=64, patch_size=8, embed_dim=64, depth=2, num_heads=2),
}
PRESETS = ("paper", "cpu")
# The timm architecture options a config may set (CPU_ARCHITECTURES' and a
# few more of the same families), with bounds past the paper's base models.
# num_heads: one count (ViT, BEiT) or one per stage (Swin).
HEADS = Option((INT, INTS), 1, 64, lengths=(1, 8))
TIMM_SCHEMA = {
    "preset": PRESET, "image_size": IMAGE_SIZE, "pretrained": weights_source(),
    "upright": flag(nullable=True), "img_size": IMAGE_SIZE,
    "patch_size": integer(1, 64), "embed_dim": integer(4, 4096), "depth": integer(1, 64),
    "num_heads": HEADS, "window_size": integer(1, 64),
    "depths": integers(1, 64, lengths=(1, 8)), "mlp_ratio": number(0.25, 16),
}


class LogitClassifier(nn.Module):
    """Wraps a timm model made with ``num_classes=1``: (B, 3, H, W) in [0, 1]
    -> (B,) logits; ``stats`` (mean, std) normalise the input (None: as is);
    ``upright`` flips its rows first (``lfid.models.normalize``)."""

    input_kind = "image"

    def __init__(self, backbone: nn.Module, image_size: int, stats: Optional[tuple] = None,
                 upright: bool = False):
        super().__init__()
        self.backbone = backbone
        self.normalize = normalizer(stats, upright)
        self.image_size = image_size
        self.resolved_config = upright_config(upright)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.backbone(self.normalize(images)).squeeze(-1)

    def set_grad_checkpointing(self, enable: bool = True) -> None:
        try:
            self.backbone.set_grad_checkpointing(enable)
        except (AttributeError, NotImplementedError, AssertionError):
            raise LfidError(f"{type(self.backbone).__name__} has no gradient checkpointing in "
                            f"timm; drop --grad-checkpointing.") from None


def _create(timm_name: str, pretrained: Optional[str], architecture: dict) -> nn.Module:
    import timm

    if timm_name not in timm.list_models() and timm_name.split(".")[0] not in timm.list_models():
        raise LfidError(f"timm has no model {timm_name!r}; see timm.list_models().")
    # num_classes=1 at creation (not a replaced .head): timm then builds the
    # head the model family expects (Swin's pools before its head).
    kwargs = dict(num_classes=1, **architecture)
    if pretrained is None:
        return timm.create_model(timm_name, pretrained=False, **kwargs)
    if pretrained == "hub":
        try:
            return timm.create_model(timm_name, pretrained=True, **kwargs)
        except TypeError:
            raise  # an argument the architecture does not take, not a download failure
        except Exception as error:  # offline: huggingface_hub or urllib errors
            raise LfidError(
                f"Could not download pretrained weights for {timm_name} ({type(error).__name__}); "
                f"on a machine without internet pass --pretrained PATH to a local weights file "
                f"(.safetensors, .pth or .bin) for the same architecture.") from None
    path = Path(pretrained)
    if path.is_dir():
        files = sorted([*path.glob("*.safetensors"), *path.glob("*.bin"), *path.glob("*.pth")])
        if not files:
            raise LfidError(f"{path} holds no .safetensors, .bin or .pth weights file.")
        path = files[0]
    if not path.exists():
        raise LfidError(f"Pretrained weights file {path} does not exist; pass an existing file "
                        f"or folder, or 'hub' to let timm download them.")
    try:
        # timm's own loader: it drops a classifier of another size (1000 ImageNet
        # classes) and adapts input layers where it can.
        model = timm.create_model(timm_name, pretrained=True,
                                  pretrained_cfg_overlay=dict(file=str(path)), **kwargs)
    except RuntimeError as error:
        raise LfidError(f"The weights in {path} do not fit {timm_name} with this "
                        f"configuration: {str(error).splitlines()[0]}") from None
    # timm only warns about weights it could not place; a file for another
    # architecture would leave most of the model at random init. Refuse that.
    classifier = model.pretrained_cfg.get("classifier", "head")
    classifiers = classifier if isinstance(classifier, (list, tuple)) else [classifier]
    stored = timm.models.load_state_dict(str(path))
    missing = [k for k in model.state_dict()
               if k not in stored and not any(k.startswith(c + ".") for c in classifiers)]
    if missing:
        raise LfidError(f"The weights in {path} do not fit {timm_name} with this configuration: "
                        f"{len(missing)} tensors are missing (first: {missing[0]}).")
    return model


@register_prefix("timm:", schema=TIMM_SCHEMA)
def build_timm_classifier(timm_name: str, preset: str = "cpu", image_size: Optional[int] = None,
                          pretrained: Optional[str] = "default", upright: Optional[bool] = None,
                          **architecture) -> nn.Module:
    """Any timm model as an LfI classifier: (B, 3, image_size, image_size) -> (B,).

    Args:
        timm_name: a timm model name (with a pretrained tag where it matters).
        preset: "paper" (224 px, pretrained weights, their mean/std) or "cpu"
            (64 px, random init, inputs in [0, 1] as they are).
        image_size: input side in pixels (the dataset's resolution); default by preset.
        pretrained: "default" (by preset), None (random init), "hub" (timm
            downloads), or a local weights file or folder.
        upright: flip the input rows so that the scene's top is row 0, as
            photographs are; default: at the paper preset and with pretrained
            weights.
        architecture: extra timm keyword arguments (embed_dim, depth, ...).
    """
    if preset not in PRESETS:
        raise LfidError(f"Unknown preset {preset!r} for {timm_name}; choose paper or cpu.")
    size = image_size or architecture.pop("img_size", None) or PRESET_IMAGE_SIZE[preset]
    architecture.pop("img_size", None)
    if pretrained == "default":  # the paper's models start from ImageNet weights
        pretrained = "hub" if preset == "paper" else None
    upright = resolve_upright(upright, preset, pretrained)
    try:
        backbone = _create(timm_name, pretrained, dict(architecture, img_size=size))
    except TypeError as error:
        if "img_size" not in str(error):
            raise LfidError(f"timm cannot build {timm_name} with {architecture}: {error}") from None
        # Convolutional networks take any input size and no img_size argument.
        backbone = _create(timm_name, pretrained, architecture)
    # Pretrained weights expect their own input statistics; a random tiny model does not.
    normalised = preset == "paper" or pretrained is not None
    stats = (tuple(backbone.pretrained_cfg["mean"]), tuple(backbone.pretrained_cfg["std"])) \
        if normalised and "mean" in backbone.pretrained_cfg else None
    return LogitClassifier(backbone, size, stats, upright)


def _family_builder(family: str):
    def build(preset: str = "cpu", pretrained: Optional[str] = "default",
              image_size: Optional[int] = None, upright: Optional[bool] = None,
              **overrides) -> nn.Module:
        if preset not in PRESETS:
            raise LfidError(f"Unknown preset {preset!r} for {family}; choose paper or cpu.")
        architecture = dict(CPU_ARCHITECTURES[family]) if preset == "cpu" else {}
        architecture.update(overrides)
        return build_timm_classifier(PAPER_TIMM_NAMES[family], preset=preset,
                                     image_size=image_size, pretrained=pretrained,
                                     upright=upright, **architecture)

    build.__doc__ = (f"{family}: timm {PAPER_TIMM_NAMES[family]}; preset 'paper' (224 px, "
                     f"ImageNet weights from the hub or a local file) or 'cpu' (tiny, 64 px, "
                     f"random init).")
    return build


for _family in PAPER_TIMM_NAMES:
    register_model(_family, schema=TIMM_SCHEMA)(_family_builder(_family))
