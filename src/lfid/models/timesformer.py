"""TimeSformer video classifier (divided space-time attention) for LfD.

The implementation is transformers' ``TimesformerForVideoClassification``;
this module only builds it from presets and gives it lfid's interface:
clips (B, T, 3, H, W) -> (B,) logits. T may be 1, 2, 4 or 8 (transformers
interpolates the time embeddings when T differs from ``num_frames``).

Presets: ``paper`` is TimeSformer-base at 8 x 224 x 224, starting from the
Kinetics-600 weights (``facebook/timesformer-base-finetuned-k600`` on the hub,
or a local folder written by ``save_pretrained``); ``cpu`` is a tiny random
model at 64 px.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn

from lfid.errors import LfidError
from lfid.models.registry import register_model

KINETICS_600 = "facebook/timesformer-base-finetuned-k600"
CPU_ARCHITECTURE = dict(image_size=64, patch_size=8, hidden_size=64, num_hidden_layers=2,
                        num_attention_heads=2, intermediate_size=128)


class VideoClassifier(nn.Module):
    """(B, T, 3, H, W) clips in [0, 1] -> (B,) logits."""

    input_kind = "clip"

    def __init__(self, network: nn.Module, image_size: int):
        super().__init__()
        self.network = network
        self.image_size = image_size

    def forward(self, clips: torch.Tensor) -> torch.Tensor:
        return self.network(pixel_values=clips).logits.squeeze(-1)


def _load_pretrained(source: str, overrides: dict) -> nn.Module:
    from transformers import TimesformerForVideoClassification

    name = KINETICS_600 if source == "hub" else source
    if source != "hub" and not Path(source).is_dir():
        raise LfidError(f"Pretrained TimeSformer folder {source} does not exist; pass a folder "
                        f"written by save_pretrained, or 'hub' for {KINETICS_600}.")
    try:
        # A 600-class Kinetics head is replaced by one logit.
        return TimesformerForVideoClassification.from_pretrained(
            name, num_labels=1, ignore_mismatched_sizes=True, **overrides)
    except OSError as error:
        raise LfidError(f"Could not load TimeSformer weights from {name} "
                        f"({str(error).splitlines()[0][:120]}); on a machine without internet "
                        f"pass --pretrained PATH to a folder saved with save_pretrained.") from None


@register_model("timesformer")
def build_timesformer(preset: str = "cpu", num_frames: int = 4, image_size: Optional[int] = None,
                      pretrained: Optional[str] = "default", **overrides) -> nn.Module:
    """timesformer: transformers' TimeSformer; preset 'paper' (base, 224 px,
    Kinetics-600 weights) or 'cpu' (tiny, 64 px, random init)."""
    from transformers import TimesformerConfig, TimesformerForVideoClassification

    if preset not in ("paper", "cpu"):
        raise LfidError(f"Unknown preset {preset!r} for timesformer; choose paper or cpu.")
    if num_frames not in (1, 2, 4, 8):
        raise LfidError(f"TimeSformer takes 1, 2, 4 or 8 frames, got {num_frames!r}.")
    if pretrained == "default":
        pretrained = "hub" if preset == "paper" else None
    architecture = dict(CPU_ARCHITECTURE) if preset == "cpu" else {}
    architecture.update(overrides)
    if image_size is not None:
        architecture["image_size"] = image_size
    architecture["num_frames"] = num_frames
    if pretrained is not None:
        network = _load_pretrained(pretrained, architecture)
    else:
        config = TimesformerConfig(num_labels=1, attention_type="divided_space_time",
                                   **architecture)
        network = TimesformerForVideoClassification(config)
    return VideoClassifier(network, network.config.image_size)
