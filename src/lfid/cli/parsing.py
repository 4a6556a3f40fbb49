"""From a command line to a command's options object, with tyro.

``parse(argv)`` finds the command (``COMMANDS``: its words, its options
class, its handler), reads ``--config FILE`` (a YAML mapping of the same
options), rewrites the spellings of the last release (one line on stderr
each), and hands the rest to tyro, which builds the options dataclass
(``lfid.cli.options``). A bad flag is answered in one line, as every lfid
error is: tyro's framed message is read back and shortened to its sentence.

A YAML file of options works wherever flags do: ``--config FILE`` turns its
keys into the flags they name, placed before the command line's own, so a
flag given goes over the file's value and both pass the same checks.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Sequence

import tyro

from lfid.cli import commands as run
from lfid.cli import options as o
from lfid.errors import LfidError
from lfid.files import read_yaml

# A YAML file of options is a few lines; anything larger is not one.
MAX_CONFIG_BYTES = 64 * 1024


@dataclass(frozen=True)
class Command:
    words: tuple
    options: type
    handler: Callable


COMMANDS = tuple(Command(tuple(words.split()), cls, handler) for words, cls, handler in (
    ("setup", o.SetupOptions, run.cmd_setup),
    ("showcase", o.ShowcaseOptions, run.cmd_showcase),
    ("evaluate", o.EvaluateOptions, run.cmd_evaluate),
    ("cache build", o.CacheBuildOptions, run.cmd_cache_build),
    ("cache info", o.CacheInfoOptions, run.cmd_cache_info),
    ("data build", o.DataBuildOptions, run.cmd_data_build),
    ("data show", o.DataShowOptions, run.cmd_data_show),
    ("train", o.TrainOptions, run.cmd_train),
    ("demo", o.DemoOptions, run.cmd_demo),
    ("experiment", o.ExperimentCommand, run.cmd_experiment),
    ("report", o.ReportOptions, run.cmd_report),
    ("heatmap", o.HeatmapOptions, run.cmd_heatmap),
    ("strip", o.StripOptions, run.cmd_strip),
    ("export", o.ExportOptions, run.cmd_export),
    ("archive", o.ArchiveOptions, run.cmd_archive),
    ("models", o.ModelsOptions, run.cmd_models),
    ("scorers", o.ScorersOptions, run.cmd_scorers),
    ("compare", o.CompareOptions, run.cmd_compare),
    ("merge", o.MergeOptions, run.cmd_merge),
))

# The last release's spellings: (command, old flag) -> the flags it now is.
# Each works for one more release and says so in one line.
RENAMED = {
    ("experiment", "--preset"): ("--scale",),
    ("data build", "--preset"): ("--data-preset",),
    ("train", "--preset"): ("--recipe", "--model-size"),
}
# Flags that may stand without a value: the value they then mean.
BARE = {"--ray": "auto", "--slurm": ""}
# Flags of the last release that no longer do anything: (values they took, why).
_CLOSED_FORM = "the interval is a closed form, the same every run"
RETIRED = {("compare", "--resamples"): (1, _CLOSED_FORM), ("compare", "--seed"): (1, _CLOSED_FORM)}


class ParseError(LfidError):
    """A command line lfid cannot run: one sentence, exit status 2."""


def parse(argv: Sequence[str]):
    """(the command, its options object) of ``argv`` (without the program
    name); ``--help`` prints and exits as usual."""
    argv = list(argv)
    command, rest = _find_command(argv)
    prog = "lfid " + " ".join(command.words)
    rest = _from_config_file(command, rest)
    rest = _old_spellings(command, rest)
    rest = _bare_values(rest)
    options = _tyro(command.options, rest, prog)
    options.check()
    return command, options


def _find_command(argv: list):
    for command in sorted(COMMANDS, key=lambda c: -len(c.words)):
        if tuple(argv[:len(command.words)]) == command.words:
            return command, argv[len(command.words):]
    if not argv or argv[0] in ("-h", "--help"):
        print(overview())
        raise SystemExit(0)
    known = sorted({c.words[0] for c in COMMANDS})
    first = argv[0]
    actions = [c.words[1] for c in COMMANDS if c.words[0] == first and len(c.words) > 1]
    if actions:
        raise ParseError(f"`lfid {first}` takes one of {', '.join(actions)}, got "
                         f"{repr(argv[1]) if len(argv) > 1 else 'none'} (see `lfid --help`).")
    raise ParseError(f"{first!r} is not an lfid command; the commands are {', '.join(known)} "
                     f"(see `lfid --help`).")


def overview() -> str:
    """``lfid --help``: every command with its one line."""
    width = max(len(" ".join(c.words)) for c in COMMANDS)
    lines = ["usage: lfid COMMAND [OPTIONS]   (lfid COMMAND --help for its options)", "",
             "The lfid command line: one console script, one command per stage.", "",
             "commands:"]
    for command in COMMANDS:
        lines.append(f"  {' '.join(command.words):<{width}}  {_summary(command.options)}")
    lines += ["", "Every command also takes --config FILE: a YAML mapping of its options "
                  "(flag names as keys), under the flags given."]
    return "\n".join(lines)


def _summary(cls) -> str:
    return " ".join((cls.__doc__ or "").split())


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _from_config_file(command: Command, rest: list) -> list:
    """``rest`` with ``--config FILE`` replaced by the flags FILE's keys name."""
    if "--config" not in rest and not any(a.startswith("--config=") for a in rest):
        return rest
    out, files = [], []
    tokens = iter(rest)
    for token in tokens:
        if token == "--config":
            path = next(tokens, None)
            if path is None:
                raise ParseError("--config takes a YAML file of options.")
            files.append(Path(path))
        elif token.startswith("--config="):
            files.append(Path(token.split("=", 1)[1]))
        else:
            out.append(token)
    given = [flag for path in files for flag in config_file_flags(command.options, path)]
    return given + out


def config_file_flags(cls, path: Path) -> list:
    """The flags a YAML file of ``cls``'s options stands for, checked: a
    mapping of its option names (dashes or underscores), no positional, each
    value a scalar (a list for options that take several)."""
    data = read_yaml(path, MAX_CONFIG_BYTES, "options file")
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ParseError(f"{path} must hold a mapping of options, got {type(data).__name__}.")
    hints = typing.get_type_hints(cls, include_extras=True)
    by_name = {f.name: f for f in fields(cls)}
    flags = []
    for key, value in data.items():
        name = str(key).replace("-", "_")
        if name not in by_name:
            raise ParseError(f"{path}: {key!r} is not an option of this command; the options: "
                             f"{', '.join(sorted(by_name))}.")
        kind = _describe(hints[name])
        if kind == "positional":
            raise ParseError(f"{path}: {key} is given on the command line, not in the file.")
        if value is None:
            continue
        if kind == "flag":
            if not isinstance(value, bool):
                raise ParseError(f"{path}: {key} is true or false, got {value!r:.40}.")
            flags.append(_flag(name) if value else "--no-" + name.replace("_", "-"))
        elif kind in ("repeated", "several"):
            items = value if isinstance(value, list) else [value]
            if not all(isinstance(v, (str, int, float)) and not isinstance(v, bool)
                       for v in items):
                raise ParseError(f"{path}: {key} is a list of values, got {value!r:.40}.")
            if kind == "repeated":
                for item in items:
                    flags += [_flag(name), str(item)]
            elif items:
                flags += [_flag(name), *map(str, items)]
        else:
            if isinstance(value, (dict, list)) or isinstance(value, bool):
                raise ParseError(f"{path}: {key} takes one value, got {value!r:.40}.")
            flags += [_flag(name), str(value)]
    return flags


def _describe(annotation) -> str:
    """How an option's annotation is given: positional, flag (a bool pair),
    repeated (the flag once a value), several (one flag, many values), value."""
    metadata = getattr(annotation, "__metadata__", ())
    if tyro.conf.Positional in metadata:
        return "positional"
    if tyro.conf.UseAppendAction in metadata:
        return "repeated"
    bare = annotation.__origin__ if metadata else annotation
    args = [a for a in typing.get_args(bare) if a is not type(None)]
    if bare is bool or (typing.get_origin(bare) is typing.Union and args == [bool]):
        return "flag"
    if typing.get_origin(bare) is tuple or any(typing.get_origin(a) is tuple for a in args):
        return "several"
    return "value"


def _old_spellings(command: Command, rest: list) -> list:
    words = " ".join(command.words)
    out, i = [], 0
    while i < len(rest):
        flag, eq, inline = rest[i].partition("=")
        i += 1
        # The values a flag took: those after it up to the next flag.
        following = 0 if eq else next((n for n, t in enumerate(rest[i:]) if t.startswith("-")),
                                      len(rest) - i)
        new = RENAMED.get((words, flag))
        retired = RETIRED.get((words, flag))
        if new:
            print(f"lfid: note: {flag} is now {' and '.join(new)}; the old spelling goes after "
                  f"this release.", file=sys.stderr)
            value = [inline] if eq else rest[i:i + min(following, 1)]
            i += 0 if eq else min(following, 1)
            for spelled in new:
                out += [spelled, *value]
        elif retired is not None:
            values, why = retired
            print(f"lfid: note: {flag} is no longer used ({why}); it goes after this release.",
                  file=sys.stderr)
            i += min(following, values)
        else:
            out.append(rest[i - 1])
    return out


def _bare_values(rest: list) -> list:
    """``--ray`` and ``--slurm`` may stand alone: their value is then put in."""
    out = []
    for i, token in enumerate(rest):
        out.append(token)
        if token in BARE and (i + 1 == len(rest) or rest[i + 1].startswith("-")):
            out.append(BARE[token])
    return out


_FRAME = re.compile(r"^[\s│╭╮╰╯─]*(.*?)[\s│╮╯─]*$")
# Where tyro's framed message turns from the problem to its advice.
_ADVICE = ("For full helptext", "Argument helptext", "Got errors", "Perhaps you meant",
           "Related options", "Expected one of")


def _tyro(cls, args: list, prog: str):
    """``cls`` from ``args`` by tyro; a bad line raises ParseError with tyro's
    sentence (its frame, title and advice left out)."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cls, args=args, prog=prog, config=(tyro.conf.DisallowNone,))
    except SystemExit as exit_:
        if exit_.code in (0, None):
            raise
        raise ParseError(_one_line(captured.getvalue(), prog)) from None


def _one_line(framed: str, prog: str) -> str:
    lines = [_FRAME.match(line).group(1).strip() for line in framed.splitlines()]
    # Without a terminal tyro draws its rules in ASCII dashes: they go too.
    lines = [line for line in lines if line.strip("-─━=")]
    body = []
    for line in lines[1:]:  # the first is the frame's title
        if line.startswith(_ADVICE):
            break
        body.append(line)
    sentence = " ".join(body or lines[:1] or ["the command line is not one lfid can run"])
    return f"{sentence.rstrip('.')} (see `{prog} --help`)."


def option_help(cls) -> dict:
    """{option name: its help text} of an options class (what its flags show)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = {}
    for f in fields(cls):
        texts = [getattr(m, "help", None) for m in getattr(hints[f.name], "__metadata__", ())]
        out[f.name] = next((t for t in texts if t), None)
    return out
