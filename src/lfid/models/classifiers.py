"""LfI image classifiers: timm's ViT, Swin and BEiT (the paper's three), and
any other timm model, with one logit for P(success | first frame).

Presets: ``paper`` is the published architecture at 224 px with ImageNet
weights; ``cpu`` is the same family at 64 px with tiny widths and depths and
random weights, for tests, CI and the demo.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn

from lfid.errors import LfidError
from lfid.models.registry import register_model

PAPER_TIMM_NAMES = {
    "vit": "vit_base_patch16_224",
    "swin": "swin_base_patch4_window7_224",
    "beit": "beit_base_patch16_224",
}
# Tiny versions of the same families, 64 px, built with timm's own arguments.
CPU_ARCHITECTURES = {
    "vit": dict(img_size=64, patch_size=8, embed_dim=64, depth=2, num_heads=2),
    "swin": dict(img_size=64, patch_size=4, window_size=4, embed_dim=32, depths=(1, 1),
                 num_heads=(2, 4)),
    "beit": dict(img_size=64, patch_size=8, embed_dim=64, depth=2, num_heads=2),
}
PRESETS = ("paper", "cpu")


class LogitClassifier(nn.Module):
    """Wraps a timm model made with ``num_classes=1``: (B, 3, H, W) -> (B,) logits."""

    input_kind = "image"

    def __init__(self, backbone: nn.Module, image_size: int):
        super().__init__()
        self.backbone = backbone
        self.image_size = image_size

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.backbone(images).squeeze(-1)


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


def build_timm_classifier(timm_name: str, image_size: int = 64,
                          pretrained: Optional[str] = None, **architecture) -> nn.Module:
    """Any timm model as an LfI classifier: (B, 3, image_size, image_size) -> (B,).

    Args:
        timm_name: a timm model name.
        image_size: input side in pixels (the dataset's resolution).
        pretrained: None (random init), "hub" (timm downloads), or a local
            weights file or folder.
        architecture: extra timm keyword arguments (embed_dim, depth, ...).
    """
    try:
        backbone = _create(timm_name, pretrained, dict(architecture, img_size=image_size))
    except TypeError:  # convolutional models take any size and no img_size argument
        backbone = _create(timm_name, pretrained, architecture)
    return LogitClassifier(backbone, image_size)


def _family_builder(family: str):
    def build(preset: str = "cpu", pretrained: Optional[str] = "default",
              image_size: Optional[int] = None, **overrides) -> nn.Module:
        if preset not in PRESETS:
            raise LfidError(f"Unknown preset {preset!r} for {family}; choose paper or cpu.")
        architecture = dict(CPU_ARCHITECTURES[family]) if preset == "cpu" else {}
        architecture.update(overrides)
        size = image_size or architecture.pop("img_size", None) or 224
        architecture.pop("img_size", None)
        if pretrained == "default":  # the paper's models start from ImageNet weights
            pretrained = "hub" if preset == "paper" else None
        return build_timm_classifier(PAPER_TIMM_NAMES[family], image_size=size,
                                     pretrained=pretrained, **architecture)

    build.__doc__ = (f"{family}: timm {PAPER_TIMM_NAMES[family]}; preset 'paper' (224 px, "
                     f"ImageNet weights from the hub or a local file) or 'cpu' (tiny, 64 px, "
                     f"random init).")
    return build


for _family in PAPER_TIMM_NAMES:
    register_model(_family)(_family_builder(_family))
