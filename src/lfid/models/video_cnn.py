"""A small video CNN for LfD at the cpu scale: a ResNet-18 per frame, then a
convolution over time.

Tiny transformers from random init need more data than the CPU miniature's
250 tasks give them; a convolutional trunk learns from little data (the cpu
DQN and the pixel ResNet, docs/cpu-miniature.md). ``video-resnet`` is that
trunk (timm's ResNet with resnet18's topology, ``lfid.models.resnet_trunk``) on
every frame of a clip, with the frames' pooled features mixed over time by a
residual 1-D convolution, then a max over time and one logit:

    clip (B, T, 3, R, R) -> trunk per frame -> (B, T, C) -> + conv1d over T
    -> max over T -> linear -> (B,)

The frames share the trunk (a 2D CNN with temporal convolution on top, the
"late temporal modelling" design), so it takes any T, 1 included, and its
cost grows with T only in the trunk. Which frame came first is known to the
temporal convolution (it is not symmetric in time). torchvision's video
ResNets (R(2+1)D) fix their widths at 64-512, too heavy for 2 cores, and
timm has no video model, so the temporal head is written here.

Presets as the DQN's: ``cpu`` ResNet-18's stages at a quarter of their widths
(behind a 64-wide stem: ``lfid.models.resnet_trunk``) at 64 px,
``paper`` its full widths at 224 px; random init (the paper's LfD model is
the pretrained TimeSformer, which this does not replace).
"""

from __future__ import annotations

from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.errors import LfidError
from lfid.models.registry import register_model
from lfid.models.schema import IMAGE_SIZE, PRESET, RESNET_CHANNELS, STEM, integer, weights_source
from lfid.models.resnet_trunk import resnet18_architecture, resnet18_trunk, with_resolved_config

PRESETS = {
    "paper": dict(image_size=224, channels=(64, 128, 256, 512)),
    "cpu": dict(image_size=64, channels=(16, 32, 64, 128)),
}


class TemporalMix(nn.Module):
    """(B, T, C) frame features -> (B, T, C): x + conv1d_k(relu(conv1d_k(x))),
    zero-padded in time, so T = 1 passes through."""

    def __init__(self, channels: int, kernel: int = 3):
        super().__init__()
        if kernel < 1 or kernel % 2 == 0:
            raise LfidError(f"The temporal kernel must be an odd positive size, got {kernel!r}.")
        self.first = nn.Conv1d(channels, channels, kernel, padding=kernel // 2)
        self.second = nn.Conv1d(channels, channels, kernel, padding=kernel // 2)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = features.transpose(1, 2)  # (B, C, T)
        return features + self.second(F.relu(self.first(x))).transpose(1, 2)


class VideoResNet(nn.Module):
    """(B, T, 3, R, R) clips in [0, 1] -> (B,) logits, any T >= 1."""

    input_kind = "clip"

    def __init__(self, image_size: int, channels: tuple, temporal_kernel: int = 3,
                 stem: str = "wide"):
        super().__init__()
        self.trunk = resnet18_trunk(3, channels, stem)
        self.temporal = TemporalMix(channels[3], temporal_kernel)
        self.reason = nn.Linear(channels[3], 1)
        self.image_size = int(image_size)

    def forward(self, clips: torch.Tensor) -> torch.Tensor:
        b, t = clips.shape[:2]
        frames = self.trunk.forward_features(clips.flatten(0, 1))  # (B*T, C, h, w)
        features = F.adaptive_max_pool2d(frames, 1).flatten(1).view(b, t, -1)
        mixed = self.temporal(features)  # (B, T, C)
        return self.reason(mixed.amax(dim=1)).squeeze(-1)


SCHEMA = {"preset": PRESET, "num_frames": integer(1, 64), "image_size": IMAGE_SIZE,
          "channels": RESNET_CHANNELS, "temporal_kernel": integer(1, 15),
          "pretrained": weights_source(), "stem": STEM}


# One video-CNN step costs about twice a tiny TimeSformer's
# (benchmarks/bench_models.py), so at the cpu recipe it trains half the steps:
# the equal training time it was measured at on dev (tune-video.yaml); in
# channels-last order, 1.33x the steps/s and 1.67x the scored candidates/s at
# 4 frames on 2 cores (benchmarks/bench_levers.py, docs/measurements.md).
@register_model("video-resnet", schema=SCHEMA,
                train_defaults={"cpu": dict(max_steps=1500, channels_last=True)})
def build_video_resnet(preset: str = "cpu", num_frames: int = 4, image_size: Optional[int] = None,
                       channels: Optional[tuple] = None, temporal_kernel: int = 3,
                       pretrained: Optional[str] = None, stem: Optional[str] = None) -> nn.Module:
    """video-resnet: a ResNet-18 per frame and a temporal convolution (LfD at
    the cpu scale); preset 'cpu' (a quarter of the widths, 64 px) or 'paper'
    (full widths, 224 px), random init. num_frames: the clips it is given
    (any count; recorded for the checkpoint, the network takes any). stem:
    "wide" (the default) or "deep" (``lfid.models.resnet_trunk``)."""
    if not isinstance(num_frames, int) or num_frames < 1:
        raise LfidError(f"num_frames must be a positive integer, got {num_frames!r}.")
    chosen = resnet18_architecture("video-resnet", PRESETS, preset, image_size, channels,
                                   pretrained)
    stem = stem or "wide"
    return with_resolved_config(VideoResNet(temporal_kernel=temporal_kernel, stem=stem, **chosen),
                                chosen, stem)
