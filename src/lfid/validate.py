"""Plain data from outside (a JSON or YAML file someone handed over) checked
against a config dataclass before the dataclass is made from it: the keys
it knows, each value of its annotated type, then the class's own checks
(``__post_init__``), every refusal one sentence naming the file.

The annotations are the dataclass's own (``Optional[int]``, ``tuple``,
``dict``, ...), so there is one source of truth per field. pydantic's
strict mode would do the same, but it is not among lfid's dependencies, and
these checks are a short table over JSON's types.
"""

from __future__ import annotations

import re
from dataclasses import MISSING, fields
from typing import Mapping

from lfid.errors import LfidError

# JSON's types per annotation (JSON has no tuples: a list stands for one).
_ALLOWED = {"str": (str,), "int": (int,), "float": (int, float), "bool": (bool,),
            "dict": (dict,), "tuple": (list, tuple), "list": (list, tuple)}
_OPTIONAL = re.compile(r"^Optional\[(.*)\]$")


def _accepts(annotation: str, value) -> bool:
    text = str(annotation).strip()
    optional = _OPTIONAL.match(text)
    if optional:
        if value is None:
            return True
        text = optional.group(1)
    base = text.split("[", 1)[0]
    allowed = _ALLOWED.get(base)
    if allowed is None:  # an annotation the table does not know: the class checks it
        return True
    if isinstance(value, bool) and bool not in allowed:
        return False  # JSON's true is not an integer here
    return isinstance(value, allowed)


def _type_words(annotation: str) -> str:
    text = str(annotation).strip()
    optional = _OPTIONAL.match(text)
    inner = (optional.group(1) if optional else text).split("[", 1)[0]
    words = {"str": "a string", "int": "an integer", "float": "a number", "bool": "true or false",
             "dict": "a mapping", "tuple": "a list", "list": "a list"}.get(inner, inner)
    return f"{words} or null" if optional else words


def dataclass_from_json(cls, data, where: str):
    """``cls(**data)`` after checking ``data``: a mapping whose keys are
    fields of ``cls``, every required one present, each value of its
    field's type; lists become tuples where the field is a tuple. Refused in
    one sentence naming ``where`` otherwise (the class's own checks too)."""
    if not isinstance(data, Mapping):
        raise LfidError(f"{where} must hold a mapping of {cls.__name__} fields, got "
                        f"{type(data).__name__}.")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise LfidError(f"{where}: {unknown[0]!r} is not a {cls.__name__} field; remove it.")
    missing = [name for name, f in known.items() if name not in data
               and f.default is MISSING and f.default_factory is MISSING]
    if missing:
        raise LfidError(f"{where} lacks the {cls.__name__} field {missing[0]!r}.")
    values = {}
    for key, value in data.items():
        annotation = known[key].type
        if not _accepts(annotation, value):
            raise LfidError(f"{where}: {key} must be {_type_words(annotation)}, got "
                            f"{value!r:.60}.")
        if isinstance(value, list) and str(annotation).startswith(("tuple", "Optional[tuple")):
            value = tuple(value)
        values[key] = value
    try:
        return cls(**values)
    except LfidError as error:
        raise LfidError(f"{where}: {error}") from None
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as error:
        # A check the class makes with plain Python, meeting data of another shape.
        first = (str(error).strip().splitlines() or [type(error).__name__])[0][:160]
        raise LfidError(f"{where} is malformed ({first}).") from None
