"""TimeSformer video classifier (divided space-time attention) for LfD.

The implementation is transformers' ``TimesformerForVideoClassification``;
this module only builds it from presets and gives it lfid's interface:
clips (B, T, 3, H, W) in [0, 1] -> (B,) logits, for T = 1, 2, 4 or 8.

The network has a fixed sequence length (``sequence_frames``): transformers'
divided attention reshapes by ``config.num_frames``, and the Kinetics
checkpoint's time embeddings are (1, 8, 768). As in the paper, every clip
shorter than that is padded with its last frame ("a standard input sequence
of eight 224x224 images"), so 1, 2, 4 frames and AD's [first, 3 predicted]
all reuse the pretrained time embeddings unchanged. Building the network
with fewer frames instead would make ``from_pretrained`` re-initialise them.

Presets: ``paper`` is TimeSformer-base, 8 x 224 x 224, from the Kinetics-600
weights (``facebook/timesformer-base-finetuned-k600`` on the hub, or a local
folder written by ``save_pretrained``), inputs normalised with that
checkpoint's image-processor statistics; ``cpu`` is a tiny random model at
64 px whose sequence is the clip itself (padding a 1-frame clip to 8 would
cost 8x the compute on a laptop for no pretrained embedding to reuse).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn

from lfid.errors import LfidError
from lfid.models.normalize import normalizer, resolve_upright, upright_config
from lfid.models.registry import register_model
from lfid.models.schema import IMAGE_SIZE, PRESET, flag, integer, weights_source

KINETICS_600 = "facebook/timesformer-base-finetuned-k600"
# image_mean / image_std of that checkpoint's preprocessor_config.json
# (VideoMAEImageProcessor); used where a local folder carries no processor file.
KINETICS_600_STATS = ((0.45, 0.45, 0.45), (0.225, 0.225, 0.225))
PAPER_SEQUENCE_FRAMES = 8
FRAME_COUNTS = (1, 2, 4, 8)
CPU_ARCHITECTURE = dict(image_size=64, patch_size=8, hidden_size=64, num_hidden_layers=2,
                        num_attention_heads=2, intermediate_size=128)
# What a checkpoint's model_config records of the network, so that a rebuild
# (random init, then the state dict) makes the same shapes without the source.
ARCHITECTURE_KEYS = tuple(CPU_ARCHITECTURE)


def pad_clip(clips: torch.Tensor, length: int) -> torch.Tensor:
    """(B, T, C, H, W) -> (B, length, C, H, W), repeating the last frame."""
    t = clips.shape[1]
    if t > length:
        raise LfidError(f"This TimeSformer takes at most {length} frames, got {t}.")
    if t == length:
        return clips
    return torch.cat([clips, clips[:, -1:].expand(-1, length - t, *clips.shape[2:])], dim=1)


class VideoClassifier(nn.Module):
    """(B, T, 3, H, W) clips in [0, 1], T <= sequence_frames -> (B,) logits."""

    input_kind = "clip"

    def __init__(self, network: nn.Module, stats: Optional[tuple], upright: bool = False):
        super().__init__()
        self.network = network
        self.normalize = normalizer(stats, upright)
        self.image_size = int(network.config.image_size)
        self.sequence_frames = int(network.config.num_frames)
        config = network.config
        self.resolved_config = {"sequence_frames": self.sequence_frames,
                                **{k: getattr(config, k) for k in ARCHITECTURE_KEYS},
                                **upright_config(upright)}

    def forward(self, clips: torch.Tensor) -> torch.Tensor:
        clips = self.normalize(pad_clip(clips, self.sequence_frames))
        return self.network(pixel_values=clips).logits.squeeze(-1)

    def set_grad_checkpointing(self, enable: bool = True) -> None:
        # transformers 5 renamed the switch (the old name warns of its removal in v6).
        verb = "enable" if enable else "disable"
        switch = getattr(self.network, f"activation_checkpointing_{verb}", None) or \
            getattr(self.network, f"gradient_checkpointing_{verb}")
        switch()


def _processor_stats(folder: Path) -> tuple:
    path = folder / "preprocessor_config.json"
    if path.exists():
        config = json.loads(path.read_text())
        if "image_mean" in config and "image_std" in config:
            return tuple(config["image_mean"]), tuple(config["image_std"])
    return KINETICS_600_STATS


def _load_pretrained(source: str) -> tuple:
    """(network with a 1-logit head, input stats) from the hub or a local folder.

    The checkpoint's own architecture is kept (nothing overridden but the
    head); any tensor other than the head that does not load is an error,
    never a silent re-initialisation."""
    from transformers import TimesformerForVideoClassification

    name = KINETICS_600 if source == "hub" else source
    if source != "hub" and not Path(source).is_dir():
        raise LfidError(f"Pretrained TimeSformer folder {source} does not exist; pass a folder "
                        f"written by save_pretrained, or 'hub' for {KINETICS_600}.")
    try:
        # ignore_mismatched_sizes: only so the 600-class head can be replaced by one logit.
        network, info = TimesformerForVideoClassification.from_pretrained(
            name, num_labels=1, ignore_mismatched_sizes=True, output_loading_info=True)
    except OSError as error:
        raise LfidError(f"Could not load TimeSformer weights from {name} "
                        f"({str(error).splitlines()[0][:120]}); on a machine without internet "
                        f"pass --pretrained PATH to a folder saved with save_pretrained.") from None
    mismatched = [entry[0] if isinstance(entry, (tuple, list)) else str(entry)
                  for entry in info.get("mismatched_keys", [])]
    missing = list(info.get("missing_keys", []))
    bad = [k for k in missing + mismatched if not k.startswith("classifier.")]
    if bad:
        raise LfidError(f"The TimeSformer weights in {name} do not fit: {len(bad)} tensors are "
                        f"missing or of another shape (first: {bad[0]}).")
    stats = KINETICS_600_STATS if source == "hub" else _processor_stats(Path(source))
    return network, stats


# Every option a config may set: the builder's and the TimesformerConfig sizes
# that CPU_ARCHITECTURE sets, bounded past the paper's base model.
SCHEMA = {
    "preset": PRESET, "num_frames": integer(1, 8), "image_size": IMAGE_SIZE,
    "pretrained": weights_source(), "sequence_frames": integer(1, 64, nullable=True),
    "upright": flag(nullable=True), "patch_size": integer(1, 64),
    "hidden_size": integer(4, 4096), "num_hidden_layers": integer(1, 64),
    "num_attention_heads": integer(1, 64), "intermediate_size": integer(4, 16384),
}


# Memory at the paper's recipe (the mathematics stay one batch of batch_size):
# TimeSformer-base on 8 x 224 px clips takes about 1 GB of activations per
# clip in eager attention, so a batch of 128 is checkpointed and accumulated
# from micro-batches of 32 to fit one 80 GB GPU (ViT, Swin and BEiT at batch
# 128 fit as they are). AD, whose classifier it is, trains the same way.
PAPER_MEMORY = dict(grad_checkpointing=True, micro_batch=32)


@register_model("timesformer", schema=SCHEMA, train_defaults={"paper": PAPER_MEMORY})
def build_timesformer(preset: str = "cpu", num_frames: int = 4, image_size: Optional[int] = None,
                      pretrained: Optional[str] = "default", sequence_frames: Optional[int] = None,
                      upright: Optional[bool] = None, **overrides) -> nn.Module:
    """timesformer: transformers' TimeSformer; preset 'paper' (base, 8 x 224 px,
    Kinetics-600 weights, clips padded to 8 frames) or 'cpu' (tiny, 64 px,
    random init).

    num_frames: frames per clip the model is given (1, 2, 4 or 8).
    sequence_frames: the network's own length (clips are padded to it); by
        default the pretrained checkpoint's, else 8 at 'paper' and
        ``num_frames`` at 'cpu'.
    upright: flip the frames' rows so that the scene's top is row 0, as in
        the Kinetics videos; default: at 'paper' and with pretrained weights.
    """
    from transformers import TimesformerConfig, TimesformerForVideoClassification

    if preset not in ("paper", "cpu"):
        raise LfidError(f"Unknown preset {preset!r} for timesformer; choose paper or cpu.")
    if num_frames not in FRAME_COUNTS:
        raise LfidError(f"TimeSformer takes 1, 2, 4 or 8 frames, got {num_frames!r}.")
    if pretrained == "default":
        pretrained = "hub" if preset == "paper" else None
    upright = resolve_upright(upright, preset, pretrained)
    if pretrained is not None:
        network, stats = _load_pretrained(pretrained)
        loaded = {"sequence_frames": network.config.num_frames,
                  "image_size": network.config.image_size}
        for key, wanted in (("sequence_frames", sequence_frames), ("image_size", image_size)):
            if wanted is not None and wanted != loaded[key]:
                raise LfidError(f"The pretrained TimeSformer has {key} {loaded[key]}, not "
                                f"{wanted}; drop the option or pass other weights.")
    else:
        architecture = dict(CPU_ARCHITECTURE) if preset == "cpu" else {}
        architecture.update(overrides)
        if image_size is not None:
            architecture["image_size"] = image_size
        architecture["num_frames"] = sequence_frames or (
            PAPER_SEQUENCE_FRAMES if preset == "paper" else num_frames)
        network = TimesformerForVideoClassification(TimesformerConfig(
            num_labels=1, attention_type="divided_space_time", **architecture))
        stats = KINETICS_600_STATS if preset == "paper" else None
    if num_frames > network.config.num_frames:
        raise LfidError(f"{num_frames} frames do not fit a TimeSformer of "
                        f"{network.config.num_frames}; pass sequence_frames >= {num_frames}.")
    return VideoClassifier(network, stats, upright)
