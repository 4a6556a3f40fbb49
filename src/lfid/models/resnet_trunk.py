"""The ResNet-18 trunk that the DQN, the pixel ResNet and the video CNN share.

timm's ResNet with resnet18's topology (BasicBlock, 2-2-2-2) at any four
stage widths, no head, initialised as torchvision's (no zero-initialised last
norm), as PHYRE's DQN trunk was; and the checks of a family's preset (image
size, widths) that those three families apply the same way.

At the cpu preset's widths (16, 32, 64, 128) the stem stays 64 wide: timm's
default stem ignores ``stem_width``, so the 7x7 stem convolution has 64
channels and layer1's first block gains a 1x1 projection from 64 to 16. The
runs archived in results/ were trained with this trunk, so it is described
here rather than changed.
"""

from __future__ import annotations

from typing import Optional

import torch.nn as nn

from lfid.errors import LfidError


def resnet18_trunk(in_chans: int, channels: tuple) -> nn.Module:
    """timm's ResNet with resnet18's topology at ``channels`` (4 stage widths),
    ``in_chans`` input channels, no head."""
    from timm.models.resnet import BasicBlock, ResNet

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


def with_resolved_config(model: nn.Module, chosen: dict) -> nn.Module:
    """``model`` with the architecture it was built at recorded for its checkpoint."""
    model.resolved_config = {"image_size": model.image_size, "channels": list(chosen["channels"])}
    return model
