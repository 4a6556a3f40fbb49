"""One registry for every model: ``build_model(name, **config)``.

A model family registers a builder with ``@register_model(name)``; the
builder takes keyword config and returns an ``nn.Module`` that maps its input
to one logit per sample (B,), except ``predrnn``, a dynamics predictor that
maps frames to frames (the AD pipeline wraps it). A family that builds a
whole namespace registers a prefix instead (``register_prefix("timm:")``:
``"timm:<name>"`` builds any timm image model). The registry knows no
family: the families register themselves when ``lfid.models`` is imported.
Every model also carries ``model.lfid_config``: the name and config it was
built from, plus what the builder resolved from its weights (a model's
``resolved_config``, such as TimeSformer's sequence length and architecture),
which checkpoints store so that a run can be rebuilt without a command line
and without the network: ``rebuild`` clears every source of pretrained
weights, since the checkpoint's state dict replaces them.
"""

from __future__ import annotations

from typing import Callable, Optional

import torch.nn as nn

from lfid.errors import LfidError

_BUILDERS: dict = {}
_PREFIXES: dict = {}  # "timm:" -> builder(name after the prefix, **config)
# What a family's models read when they score candidates, where it is not
# what they train on: AD trains on clips and scores from first frames.
_SCORES_FROM: dict = {}


def register_model(name: str, scores_from: Optional[str] = None) -> Callable:
    """Register a family's builder. scores_from: the input ("image") its
    models score candidates from where it differs from their training input."""
    def decorate(builder: Callable) -> Callable:
        if name in _BUILDERS:
            raise ValueError(f"model {name!r} is registered twice")
        _BUILDERS[name] = builder
        if scores_from is not None:
            _SCORES_FROM[name] = scores_from
        return builder

    return decorate


def scoring_input(name: str, trained_on: str) -> str:
    """What a model of family ``name`` trained on ``trained_on`` input
    ("image" or "clip") reads when it scores candidates."""
    return _SCORES_FROM.get(name, trained_on)


def register_prefix(prefix: str) -> Callable:
    """Register ``builder(suffix, **config)`` for every name ``prefix + suffix``."""
    def decorate(builder: Callable) -> Callable:
        if prefix in _PREFIXES:
            raise ValueError(f"model prefix {prefix!r} is registered twice")
        _PREFIXES[prefix] = builder
        return builder

    return decorate


def list_models() -> list:
    """Registered names (the prefixes are listed by ``list_prefixes``)."""
    return sorted(_BUILDERS)


def list_prefixes() -> list:
    return sorted(_PREFIXES)


def build_model(name: str, **config) -> nn.Module:
    """Build a registered model, or one named by a registered prefix."""
    prefix = next((p for p in _PREFIXES if name.startswith(p)), None)
    if prefix is not None:
        model = _PREFIXES[prefix](name[len(prefix):], **config)
    elif name in _BUILDERS:
        model = _BUILDERS[name](**config)
    else:
        others = "".join(f" or {p}<name>" for p in list_prefixes())
        raise LfidError(f"Unknown model {name!r}; choose one of {', '.join(list_models())}"
                        f"{others}.")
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
