"""One registry for every model: ``build_model(name, **config)``.

A model family registers a builder with ``@register_model(name)``; the
builder takes keyword config and returns an ``nn.Module`` that maps its input
to one logit per sample (B,), except ``predrnn``, a dynamics predictor that
maps frames to frames (the AD pipeline wraps it). ``"timm:<name>"`` builds any timm image model.
Every model also carries ``model.lfid_config``: the name and config it was
built from, plus what the builder resolved from its weights (a model's
``resolved_config``, such as TimeSformer's sequence length and architecture),
which checkpoints store so that a run can be rebuilt without a command line
and without the network: ``rebuild`` clears every source of pretrained
weights, since the checkpoint's state dict replaces them.
"""

from __future__ import annotations

from typing import Callable

import torch.nn as nn

from lfid.errors import LfidError

_BUILDERS: dict = {}
TIMM_PREFIX = "timm:"


def register_model(name: str) -> Callable:
    def decorate(builder: Callable) -> Callable:
        if name in _BUILDERS:
            raise ValueError(f"model {name!r} is registered twice")
        _BUILDERS[name] = builder
        return builder

    return decorate


def list_models() -> list:
    """Registered names (plus ``timm:<any timm model>``)."""
    return sorted(_BUILDERS)


def build_model(name: str, **config) -> nn.Module:
    """Build a registered model, or ``timm:<name>`` for any timm image model."""
    from lfid.models import classifiers, lfd, timesformer  # noqa: F401  (they register)

    if name.startswith(TIMM_PREFIX):
        model = classifiers.build_timm_classifier(timm_name=name[len(TIMM_PREFIX):], **config)
    elif name in _BUILDERS:
        model = _BUILDERS[name](**config)
    else:
        raise LfidError(f"Unknown model {name!r}; choose one of {', '.join(list_models())} "
                        f"or timm:<any timm model name>.")
    model.lfid_config = {"name": name, **config, **getattr(model, "resolved_config", {})}
    return model


def is_weights_source(key: str) -> bool:
    """Config keys that name pretrained weights: ``pretrained``, ``classifier_pretrained``..."""
    return key == "pretrained" or key.endswith("_pretrained")


def rebuild(lfid_config: dict) -> nn.Module:
    """A model from its stored ``lfid_config`` (random weights; load a state
    dict next). Never reads a hub or a file: every weights source is cleared."""
    config = {k: (None if is_weights_source(k) else v) for k, v in lfid_config.items()}
    return build_model(config.pop("name"), **config)
