"""The ResNet-18 trunk that the DQN, the pixel ResNet and the video CNN share.

timm's ResNet with resnet18's topology (BasicBlock, 2-2-2-2) at any four
stage widths, no head, initialised as torchvision's (no zero-initialised last
norm), as PHYRE's DQN trunk was; and the checks of a family's preset (image
size, widths) that those three families apply the same way.

At the cpu preset's widths (16, 32, 64, 128) the stem stays 64 wide: timm's
default stem ignores ``stem_width``, so the 7x7 stem convolution has 64
channels and layer1's first block gains a 1x1 projection from 64 to 16. The
runs archived in results/ were trained with this trunk, so it stays the
default. ``stem="deep"`` swaps it for timm's deep stem (three 3x3
convolutions, the ResNet-C stem of "Bag of Tricks", He et al. 2019) at half,
half and all of the first stage's width, so layer1 needs no projection: at
32 px and 8 frames a training step of the video CNN costs about 1.5x less
and a forward pass 2x less on 2 cores (docs/measurements.md). The DQN keeps
the wide stem (PHYRE's trunk).
"""

from __future__ import annotations

from typing import Optional

import torch.nn as nn

from lfid.errors import LfidError


STEMS = ("wide", "deep")


def resnet18_trunk(in_chans: int, channels: tuple, stem: str = "wide") -> nn.Module:
    """timm's ResNet with resnet18's topology at ``channels`` (4 stage widths),
    ``in_chans`` input channels, no head; ``stem``: "wide" (timm's default,
    one 64-wide 7x7 convolution) or "deep" (three 3x3 convolutions ending at
    ``channels[0]``)."""
    from timm.models.resnet import BasicBlock, ResNet

    if stem not in STEMS:
        raise LfidError(f"Unknown stem {stem!r}; choose {' or '.join(STEMS)}.")
    if stem == "deep":  # timm's deep stem ends at 2 * stem_width channels
        return ResNet(BasicBlock, (2, 2, 2, 2), num_classes=0, in_chans=in_chans,
                      channels=tuple(channels), stem_type="deep",
                      stem_width=max(1, channels[0] // 2), zero_init_last=False)
    return ResNet(BasicBlock, (2, 2, 2, 2), num_classes=0, in_chans=in_chans,
                  channels=tuple(channels), stem_width=channels[0], zero_init_last=False)


def resnet18_architecture(family: str, presets: dict, preset: str, image_size: Optional[int],
                          channels: Optional[tuple], pretrained: Optional[str]) -> dict:
    """{"image_size", "channels"} of a ResNet-18 family's preset (``presets``:
    the family's table), with the caller's overrides checked. These families
    train from random init, so any weights source but the default is refused."""
    if pretrained not in (None, "default"):
        raise LfidError(f"{family} trains from random init (it has no pretrained "
                        f"weights); drop the pretrained option.")
    if preset not in presets:
        raise LfidError(f"Unknown preset {preset!r} for {family}; choose paper or cpu.")
    chosen = dict(presets[preset])
    if image_size is not None:
        chosen["image_size"] = image_size
    if channels is not None:
        if len(channels) != 4 or not all(isinstance(c, int) and c > 0 for c in channels):
            raise LfidError(f"{family} channels are 4 positive widths (one per stage), got "
                            f"{channels!r}.")
        chosen["channels"] = tuple(channels)
    return chosen


def with_resolved_config(model: nn.Module, chosen: dict, stem: str = "wide") -> nn.Module:
    """``model`` with the architecture it was built at recorded for its
    checkpoint (the stem only where it is not the default, so earlier
    checkpoints' configs stay as they were)."""
    model.resolved_config = {"image_size": model.image_size, "channels": list(chosen["channels"])}
    if stem != "wide":
        model.resolved_config["stem"] = stem
    return model
