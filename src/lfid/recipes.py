"""A training run's config from a recipe: ``preset_config``.

The recipe's fields (``lfid.train_config.TRAIN_PRESETS``: the paper's, the
CPU miniature's), then what the model's family registered for that recipe
(``register_model(train_defaults=...)``: memory settings, PHYRE's DQN's own
recipe; outside packages' families alike), then the run's own fields.
"""

from __future__ import annotations

from dataclasses import replace

from lfid.errors import LfidError
from lfid.train_config import TRAIN_PRESETS, TrainConfig


def preset_config(preset: str, **fields) -> TrainConfig:
    """A TrainConfig from a recipe preset ('paper' or 'cpu'), the model
    family's settings under it, and explicit fields."""
    from lfid.models import registry  # importing lfid.models registers every family

    if preset not in TRAIN_PRESETS:
        raise LfidError(f"Unknown training preset {preset!r}; choose paper or cpu.")
    family = registry.family_of(fields.get("model", TrainConfig.model))
    merged = {**TRAIN_PRESETS[preset], **registry.train_defaults(family, preset), **fields}
    if "micro_batch" not in fields and merged.get("micro_batch"):
        # A memory default never exceeds a smaller batch that a run asks for.
        merged["micro_batch"] = min(merged["micro_batch"], merged.get("batch_size", 128))
    return replace(TrainConfig(train_data=fields.pop("train_data")), **merged)
