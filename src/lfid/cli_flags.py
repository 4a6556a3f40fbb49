"""Command-line flags made from the config dataclasses.

A config's fields are its flags: the flag's name is the field's (``lr_min``
-> ``--lr-min``), its type comes from the field's annotation, its help from
the entry for that field in the class docstring (``name: text``, or
``a, b: text`` for several fields), and its default is None, meaning "what
the preset, recipe or scale sets". The config validates the values when it
is made, so there is one rule for each value, not one in the parser and one
in the config. A field without a docstring entry cannot become a flag:
``config_flags`` refuses it, and a test builds every parser.

Renamed flags keep their old spelling for one release (``renamed``): it works
as the new one and says so in one line on stderr.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import MISSING, fields
from typing import Iterable, Optional

# Where a field's annotation names one of these, the flag parses with it.
_TYPES = {"int": int, "float": float, "str": str}
_ENTRY = re.compile(r"^\s{4}([a-z_]+(?:, [a-z_]+)*): (.*)$")


def field_docs(cls) -> dict:
    """{field name: its help text} from the ``name: text`` entries of the
    class docstring (continuation lines indented further)."""
    docs, current = {}, None
    for line in (cls.__doc__ or "").splitlines():
        match = _ENTRY.match(line)
        if match:
            current = match.group(1).split(", ")
            for name in current:
                docs[name] = match.group(2).strip()
        elif current and line.startswith(" " * 8) and line.strip():
            for name in current:
                docs[name] += " " + line.strip()
        else:
            current = None
    return docs


def _value_type(annotation: str):
    """int / float / str / bool from 'int', 'Optional[float]', ..."""
    inner = re.sub(r"^Optional\[(.*)\]$", r"\1", str(annotation).strip())
    if inner == "bool":
        return bool
    if inner not in _TYPES:
        raise TypeError(f"no flag type for the annotation {annotation!r}")
    return _TYPES[inner]


def config_flags(parser: argparse.ArgumentParser, cls, names: Iterable[str], *,
                 default_is: str, flag_names: Optional[dict] = None,
                 choices: Optional[dict] = None, types: Optional[dict] = None,
                 metavars: Optional[dict] = None) -> None:
    """Add a flag for each of ``names`` (fields of the dataclass ``cls``).

    default_is: what an absent flag means, in words ("the recipe's").
    flag_names: field -> flag spelling where it differs (num_actions -> actions).
    choices: field -> allowed values; types: field -> a parsing function.
    Booleans become --name / --no-name.
    """
    by_name = {f.name: f for f in fields(cls)}
    docs = field_docs(cls)
    for name in names:
        field = by_name[name]
        if name not in docs:
            raise TypeError(f"{cls.__name__}.{name} has no entry in the class docstring, "
                            f"so it has no help text for its flag")
        spelled = (flag_names or {}).get(name, name).replace("_", "-")
        default = None if field.default is MISSING else field.default
        help_text = f"{docs[name].rstrip('.')} (default: {default_is}"
        help_text += f"; {default!r} where that sets none)" if default is not None else ")"
        kwargs = {"dest": name, "default": None, "help": help_text.replace("%", "%%")}
        kind = _value_type(field.type)
        if kind is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = (types or {}).get(name, kind)
            if name in (choices or {}):
                kwargs["choices"] = tuple(choices[name])
            if name in (metavars or {}):
                kwargs["metavar"] = metavars[name]
        parser.add_argument(f"--{spelled}", **kwargs)


def config_values(args: argparse.Namespace, names: Iterable[str]) -> dict:
    """The fields among ``names`` that the command line set."""
    return {name: getattr(args, name) for name in names if getattr(args, name, None) is not None}


class Renamed(argparse.Action):
    """An old spelling: stores into the new flag's destinations and says,
    once, what the flag is called now."""

    def __init__(self, option_strings, dest, new: str, also: tuple = (), **kwargs):
        self.new, self.also = new, also
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        for dest in (self.dest, *self.also):
            setattr(namespace, dest, values)
        print(f"lfid: note: {option_string} is now {self.new}; the old spelling goes after this "
              f"release.", file=sys.stderr)


def renamed(parser: argparse.ArgumentParser, old: str, new: str, dest: str,
            also: tuple = (), choices: Optional[Iterable] = None) -> None:
    """Accept ``old`` as ``new`` (storing into ``dest`` and ``also``) with a notice."""
    parser.add_argument(old, action=Renamed, dest=dest, new=new, also=also,
                        choices=tuple(choices) if choices is not None else None)
