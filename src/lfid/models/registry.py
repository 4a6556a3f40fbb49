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
weights at every depth, since the checkpoint's state dict replaces them,
checks the config against the family's schema (``lfid.models.schema``) and
counts its parameters on the meta device before it allocates anything.
"""

from __future__ import annotations

from typing import Callable, Mapping, Optional

import torch
import torch.nn as nn

from lfid.errors import LfidError
from lfid.models.contract import check_contract
from lfid.models.schema import MAX_PARAMETERS, check_config, clear_weights_sources
from lfid.plugins import PluginLoader

_BUILDERS: dict = {}
_PREFIXES: dict = {}  # "timm:" -> builder(name after the prefix, **config)
_SCHEMAS: dict = {}  # family name or prefix -> {key: Option}
_SOURCES: dict = {}  # family name or prefix -> where it came from ("lfid", or a package)
PLUGIN_GROUP = "lfid.models"  # the entry-point group outside packages register families in
# Outside packages' families: where the ones registering now come from.
_PLUGINS = PluginLoader(PLUGIN_GROUP, "model plugin", "its families are not registered")
# What a family's models read when they score candidates, where it is not
# what they train on: AD trains on clips and scores from first frames.
_SCORES_FROM: dict = {}
# family -> {recipe ("paper", "cpu"): TrainConfig fields the family trains with}
_TRAIN_DEFAULTS: dict = {}


def register_model(name: str, scores_from: Optional[str] = None,
                   schema: Optional[Mapping] = None,
                   train_defaults: Optional[Mapping] = None) -> Callable:
    """Register a family's builder. scores_from: the input ("image") its
    models score candidates from where it differs from their training input;
    schema: {key: lfid.models.schema.Option} of every config key the builder
    takes (a family without one builds, but its stored runs do not load);
    train_defaults: {recipe: {TrainConfig field: value}}, what the family's
    runs take under that recipe before the run's own fields (its memory
    settings, or a recipe of its own such as PHYRE's DQN's)."""
    def decorate(builder: Callable) -> Callable:
        if name in _BUILDERS:
            raise ValueError(f"model {name!r} is registered twice")
        # Checked before anything is registered: a refused family leaves no trace.
        checked = None if train_defaults is None else _checked_train_defaults(name, train_defaults)
        _BUILDERS[name] = builder
        _SOURCES[name] = _PLUGINS.source
        if schema is not None:
            _SCHEMAS[name] = dict(schema)
        if scores_from is not None:
            _SCORES_FROM[name] = scores_from
        if checked is not None:
            _TRAIN_DEFAULTS[name] = checked
        return builder

    return decorate


def _checked_train_defaults(name: str, defaults: Mapping) -> dict:
    """A family's training defaults, refused in one sentence where a recipe
    or a field is not one lfid knows (checked when the family registers)."""
    from dataclasses import fields

    from lfid.train_config import TRAIN_PRESETS, TrainConfig

    known = {f.name for f in fields(TrainConfig)} - {"train_data", "model", "model_config"}
    if not isinstance(defaults, Mapping):
        raise LfidError(f"Model family {name!r}: train_defaults must map a recipe to fields.")
    for recipe, values in defaults.items():
        if recipe not in TRAIN_PRESETS or not isinstance(values, Mapping):
            raise LfidError(f"Model family {name!r}: train_defaults has {recipe!r}; its keys are "
                            f"recipes ({', '.join(TRAIN_PRESETS)}), each with fields.")
        unknown = sorted(set(values) - known)
        if unknown:
            raise LfidError(f"Model family {name!r}: train_defaults[{recipe!r}] sets "
                            f"{', '.join(unknown)}, not fields of a training run.")
    return {recipe: dict(values) for recipe, values in defaults.items()}


def train_defaults(name: str, recipe: str) -> dict:
    """The TrainConfig fields family ``name`` registered for ``recipe`` ({} if none)."""
    return dict(_TRAIN_DEFAULTS.get(name, {}).get(recipe, {}))


def family_of(name: str) -> str:
    """The family a model name belongs to: itself, or its prefix ("timm:")."""
    prefix = _prefix_of(name) if isinstance(name, str) else None
    return prefix if prefix is not None else name


def scoring_input(name: str, trained_on: str) -> str:
    """What a model of family ``name`` trained on ``trained_on`` input
    ("image" or "clip") reads when it scores candidates."""
    return _SCORES_FROM.get(name, trained_on)


def register_prefix(prefix: str, schema: Optional[Mapping] = None) -> Callable:
    """Register ``builder(suffix, **config)`` for every name ``prefix + suffix``."""
    def decorate(builder: Callable) -> Callable:
        if prefix in _PREFIXES:
            raise ValueError(f"model prefix {prefix!r} is registered twice")
        _PREFIXES[prefix] = builder
        _SOURCES[prefix] = _PLUGINS.source
        if schema is not None:
            _SCHEMAS[prefix] = dict(schema)
        return builder

    return decorate


def list_models() -> list:
    """Registered names (the prefixes are listed by ``list_prefixes``)."""
    return sorted(_BUILDERS)


def list_prefixes() -> list:
    return sorted(_PREFIXES)


def _prefix_of(name: str) -> Optional[str]:
    return next((p for p in _PREFIXES if name.startswith(p)), None)


def schema_of(name) -> Optional[dict]:
    """The config schema of family ``name`` (or of its prefix); None if it declares none."""
    if not isinstance(name, str):
        return None
    prefix = _prefix_of(name)
    return _SCHEMAS.get(prefix if prefix is not None else name)


def check_model_config(name: str, config: Mapping, where: str = "model config") -> None:
    """Refuse, in one sentence naming ``where``, a config that family
    ``name``'s schema does not allow (a family without one is not checked)."""
    schema = schema_of(name)
    if schema is not None:
        check_config(name, config, schema, where, schema_of)


def build_model(name: str, **config) -> nn.Module:
    """Build a registered model, or one named by a registered prefix; its
    config is checked against the family's schema first."""
    check_model_config(name, config)
    return _construct(name, config)


def _construct(name: str, config: dict) -> nn.Module:
    """The builder's model, its contract checked and its ``lfid_config`` set
    (the config already checked)."""
    prefix = _prefix_of(name)
    if prefix is not None:
        model = _PREFIXES[prefix](name[len(prefix):], **config)
    elif name in _BUILDERS:
        model = _BUILDERS[name](**config)
    else:
        others = "".join(f" or {p}<name>" for p in list_prefixes())
        raise LfidError(f"Unknown model {name!r}; choose one of {', '.join(list_models())}"
                        f"{others}.")
    check_contract(name, model)
    model.lfid_config = {"name": name, **config, **getattr(model, "resolved_config", {})}
    return model


def source_of(name: str) -> str:
    """Where family (or prefix) ``name`` came from: "lfid", or the package and entry point."""
    return _SOURCES.get(name, "lfid")


def load_plugins(log=None) -> list:
    """Load every entry point of the group ``lfid.models`` (an outside
    package's module that registers its families when imported); [(entry
    point, error)] for those that failed, reported in one line each and left
    out (``lfid.plugins``)."""
    return _PLUGINS.load(log)


def is_weights_source(key: str) -> bool:
    """Config keys that name pretrained weights: ``pretrained``, ``classifier_pretrained``..."""
    return key == "pretrained" or key.endswith("_pretrained")


def checked_config(lfid_config, where: str = "the stored model config") -> dict:
    """A stored ``lfid_config`` with every weights source cleared (at any
    depth), checked against its family's schema and its parameter count
    (counted on the meta device, nothing allocated); refused in one sentence
    naming ``where`` otherwise."""
    if not isinstance(lfid_config, Mapping):
        raise LfidError(f"{where} is not a mapping of model options; export or train the run "
                        f"again.")
    name = lfid_config.get("name")
    if not isinstance(name, str) or (name not in _BUILDERS and _prefix_of(name) is None):
        raise LfidError(f"{where} names no registered model ({name!r:.60}); choose one of "
                        f"{', '.join(list_models())}.")
    schema = schema_of(name)
    if schema is None:
        raise LfidError(f"{where}: model family {name!r} declares no config schema, so its "
                        f"stored config cannot be checked; register it with schema=...")
    config = clear_weights_sources(dict(lfid_config), is_weights_source)
    del config["name"]
    check_config(name, config, schema, where, schema_of)
    try:
        with torch.device("meta"):  # shapes only: no memory is allocated
            shapes = _construct(name, dict(config))
    except LfidError as error:
        raise LfidError(f"{where}: {error}") from None
    except Exception as error:  # the builder's own refusal of a combination of sizes
        first = (str(error).strip().splitlines() or [type(error).__name__])[0][:160]
        raise LfidError(f"{where}: {name} cannot be built with these options ({first}).") from None
    count = sum(p.numel() for p in shapes.parameters())
    if count > MAX_PARAMETERS:
        raise LfidError(f"{where}: this {name} would have {count:,} parameters, above lfid's "
                        f"bound of {MAX_PARAMETERS:,}; refused before allocating it.")
    return {"name": name, **config}


def rebuild(lfid_config: dict, where: str = "the stored model config") -> nn.Module:
    """A model from its stored ``lfid_config`` (random weights; load a state
    dict next). Never reads a hub or a file: every weights source is cleared,
    and the config is checked (``checked_config``) before anything is built."""
    config = checked_config(lfid_config, where)
    return _construct(config.pop("name"), config)


def describe_families() -> list:
    """[(name, input kind, source, option names)] of every registered family
    and prefix, each built at its defaults on the meta device (nothing is
    allocated) to read its input kind."""
    rows = []
    # A prefix is built with an example name (timm's resnet18); an outside one shows "?".
    examples = {name: name for name in list_models()}
    examples.update({prefix: prefix + "resnet18" for prefix in list_prefixes()})
    for family, example in examples.items():
        try:
            with torch.device("meta"):
                kind = build_model(example).input_kind
        except Exception:  # a family that needs options to build: its kind shows as "?"
            kind = "?"
        label = family + "<name>" if family in _PREFIXES else family
        rows.append((label, kind, source_of(family), sorted(_SCHEMAS.get(family, {}))))
    return rows
