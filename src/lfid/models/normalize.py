"""Per-channel input normalisation that a model carries with its weights.

Every lfid model takes RGB in [0, 1] (the palette lookup of
``lfid.data.dataset.frames_to_tensor``). A pretrained backbone expects the
mean and std it was trained with (timm's pretrained config for image models,
the image processor's for TimeSformer), so the model subtracts and divides
itself. The statistics are persistent buffers: a checkpoint carries them, and
a model rebuilt from it (random init, then the state dict) normalises exactly
as the one that was trained, with no network access.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
import torch.nn as nn

IDENTITY = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


class Normalize(nn.Module):
    """(..., 3, H, W) in [0, 1] -> (x - mean) / std, channel-wise."""

    def __init__(self, mean: Sequence[float] = IDENTITY[0], std: Sequence[float] = IDENTITY[1]):
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)

    def stats(self) -> tuple:
        """(mean, std) as tuples of floats."""
        return tuple(self.mean.flatten().tolist()), tuple(self.std.flatten().tolist())


def normalizer(stats: Optional[tuple]) -> Normalize:
    """A Normalize from (mean, std), or the identity for None."""
    return Normalize(*(stats or IDENTITY))
