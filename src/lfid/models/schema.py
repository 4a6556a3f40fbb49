"""What a family's construction config may hold: every key with its JSON type
and bounds, so that a stored config (a checkpoint's or an exported folder's
``config.json``) is checked before anything is built, read or allocated.

A family declares its schema when it registers (``register_model(name,
schema=...)``). The schemas are closed: a key they do not name is refused,
so no stored config can hand a builder a path (``checkpoint_path``,
``pretrained_cfg_overlay``, ...). The only keys that may name weights are the
weights sources (``pretrained``, ``*_pretrained``), which ``rebuild`` clears
at every depth before the check, since a checkpoint's state dict replaces
them. Bounds keep every size within what a model of the family can be
(a ViT's ``embed_dim`` of 2**20 would ask for terabytes); the registry then
counts the parameters on PyTorch's meta device, which allocates nothing,
before it builds the model for real.

pydantic or jsonschema would validate the types, but lfid's dependencies
carry neither, and the checks here are a dozen lines over plain JSON.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional

from lfid.errors import LfidError

INT, FLOAT, BOOL, STR, INTS, CONFIG = "int", "float", "bool", "str", "ints", "config"
_TYPE_NAMES = {INT: "an integer", FLOAT: "a number", BOOL: "true or false", STR: "a string",
               INTS: "a list of integers", CONFIG: "a mapping"}


@dataclass(frozen=True)
class Option:
    """One config key.

    kinds: the JSON types it takes (INT, FLOAT, BOOL, STR, INTS, CONFIG).
    low, high: inclusive bounds of a number (of every item of INTS).
    choices: the values it takes, where only some are meaningful.
    nullable: null is allowed (the builder's default).
    lengths: (shortest, longest) of an INTS list.
    family_key: for CONFIG, the sibling key that names the family whose
        schema the nested mapping follows (AD's ``classifier_config``), and
        family_default the family where that key is absent.
    """

    kinds: tuple
    low: Optional[float] = None
    high: Optional[float] = None
    choices: tuple = ()
    nullable: bool = False
    lengths: tuple = (1, 8)
    family_key: Optional[str] = None
    family_default: Optional[str] = None


def integer(low: int, high: int, nullable: bool = False) -> Option:
    return Option((INT,), low, high, nullable=nullable)


def number(low: float, high: float, nullable: bool = False) -> Option:
    return Option((INT, FLOAT), low, high, nullable=nullable)


def flag(nullable: bool = False) -> Option:
    return Option((BOOL,), nullable=nullable)


def choice(*values, nullable: bool = False) -> Option:
    kinds = tuple(dict.fromkeys(INT if isinstance(v, int) else STR for v in values))
    return Option(kinds, choices=tuple(values), nullable=nullable)


def integers(low: int, high: int, lengths: tuple, nullable: bool = True) -> Option:
    return Option((INTS,), low, high, nullable=nullable, lengths=lengths)


def weights_source() -> Option:
    """A weights source at build time: "default", "hub" or a local path; a
    stored config's is cleared before the check, so only null passes there."""
    return Option((STR,), nullable=True)


def nested(family_key: str, default: str) -> Option:
    return Option((CONFIG,), nullable=True, family_key=family_key, family_default=default)


# What every family's size keys share: images up to 512 px (the paper's are
# 224 and 256), ResNet stage widths up to 2048.
IMAGE_SIZE = integer(8, 512, nullable=True)
PRESET = choice("paper", "cpu")
RESNET_CHANNELS = integers(1, 2048, lengths=(4, 4))
# A ResNet-18 trunk's stem (lfid.models.resnet_trunk.STEMS); null: "wide".
STEM = choice("wide", "deep", nullable=True)
# A bound on any stored model: 1e9 parameters (4 GB in fp32), five times the
# largest paper model (AD at the paper preset: 201 M).
MAX_PARAMETERS = 1_000_000_000


def _kind(value) -> Optional[str]:
    if isinstance(value, bool):
        return BOOL
    if isinstance(value, int):
        return INT
    if isinstance(value, float):
        return FLOAT
    if isinstance(value, str):
        return STR
    if isinstance(value, (list, tuple)):
        return INTS if all(isinstance(v, int) and not isinstance(v, bool) for v in value) else None
    if isinstance(value, Mapping):
        return CONFIG
    return None


def _within(option: Option, value: float) -> bool:
    return ((option.low is None or value >= option.low)
            and (option.high is None or value <= option.high))


def check_config(family: str, config: Mapping, schema: Mapping, where: str,
                 schema_of=None, prefix: str = "") -> None:
    """Refuse, in one sentence naming ``where`` and the key, a config that
    does not follow ``schema``: an unknown key, a value of another type,
    outside its bounds or choices. ``schema_of(family)`` gives a nested
    config's schema (AD's classifier)."""
    if not isinstance(config, Mapping):
        raise LfidError(f"{where}: the {family} config must be a mapping, got "
                        f"{type(config).__name__}; export or train the run again.")
    for key, value in config.items():
        name = f"{prefix}{key}"
        option = schema.get(key)
        if option is None:
            known = ", ".join(sorted(schema))
            raise LfidError(f"{where}: {name!r} is not an option of {family} (its options: "
                            f"{known}); remove it.")
        if value is None:
            if not option.nullable:
                raise LfidError(f"{where}: {name} of {family} cannot be null; set it or remove it.")
            continue
        kind = _kind(value)
        if kind not in option.kinds:
            wanted = " or ".join(_TYPE_NAMES[k] for k in option.kinds)
            raise LfidError(f"{where}: {name} of {family} must be {wanted}, got {value!r:.60}; "
                            f"fix or remove it.")
        if option.choices and value not in option.choices:
            raise LfidError(f"{where}: {name} of {family} must be one of "
                            f"{', '.join(map(str, option.choices))}, got {value!r:.60}.")
        if kind in (INT, FLOAT) and not _within(option, value):
            raise LfidError(f"{where}: {name} of {family} is {value!r}, outside its bounds "
                            f"[{option.low}, {option.high}].")
        if kind == INTS:
            shortest, longest = option.lengths
            if not shortest <= len(value) <= longest or not all(_within(option, v) for v in value):
                raise LfidError(f"{where}: {name} of {family} must be {shortest}-{longest} "
                                f"integers in [{option.low}, {option.high}], got {value!r:.60}.")
        if kind == CONFIG:
            inner = config.get(option.family_key, option.family_default)
            inner_schema = schema_of(inner) if schema_of is not None else None
            if inner_schema is None:
                raise LfidError(f"{where}: {name} of {family} follows the schema of "
                                f"{option.family_key} {inner!r}, which declares none.")
            check_config(str(inner), value, inner_schema, where, schema_of, prefix=f"{name}.")


def clear_weights_sources(config, is_source) -> object:
    """``config`` with every weights-source key set to None, at every depth."""
    if isinstance(config, Mapping):
        return {k: (None if is_source(k) else clear_weights_sources(v, is_source))
                for k, v in config.items()}
    if isinstance(config, list):
        return [clear_weights_sources(v, is_source) for v in config]
    return config
