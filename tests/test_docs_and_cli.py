"""What the docs and the command line promise: the layout names every
module, nothing cites a file the repository lacks, every flag has help, old
spellings still work with a notice, and `--help` offers nothing the command
then refuses."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lfid
from lfid.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
PACKAGE = Path(lfid.__file__).parent


def _layout_block() -> str:
    text = (REPO / "docs" / "reference.md").read_text()
    start = text.index("## Layout")
    return text[start:text.index("```", text.index("```", start) + 3)]


def test_the_layout_names_every_module_with_its_job():
    block = _layout_block()
    listed = {}
    folder = ""
    for line in block.splitlines():
        match = re.match(r"^  (\s*)([a-z_]+)(\.py|/)\s*(.*)$", line)
        if not match:
            continue
        indent, name, kind, job = match.groups()
        if kind == "/":
            folder = name + "/" if indent == "" else folder
            continue
        listed[(folder if indent else "") + name + ".py"] = job.strip()
    modules = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                     if p.name != "__init__.py")
    missing = [m for m in modules if m not in listed]
    assert not missing, f"docs/reference.md's layout lacks {missing}"
    assert all(listed[m] for m in modules), "a module is listed without its job"


def _cited_files(text: str) -> set:
    """Markdown link targets, and files named as docs/... or ../... or in
    capitals (REFERENCE.md and the like)."""
    links = re.findall(r"\]\(([^)#\s]+\.md)", text)
    named = re.findall(r"(?<![\w/$.-])((?:\.\./|docs/)[\w./-]+\.md|[A-Z]+\.md)\b", text)
    return {c for c in links + named if "://" not in c}


def test_nothing_cites_a_file_the_repository_lacks():
    sources = [*REPO.glob("*.md"), *(REPO / "docs").rglob("*.md"), *PACKAGE.rglob("*.py")]
    bad = []
    for source in sources:
        for cited in _cited_files(source.read_text()):
            candidates = [source.parent / cited, REPO / cited, REPO / "docs" / cited]
            if not any(c.exists() and c.resolve().is_relative_to(REPO) for c in candidates):
                bad.append(f"{source.relative_to(REPO)} cites {cited}")
    assert not bad, bad


def _actions(parser: argparse.ArgumentParser, prefix: str = "lfid"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _actions(sub, f"{prefix} {name}")
        elif not isinstance(action, argparse._HelpAction):
            yield prefix, action


def test_every_flag_has_help():
    missing = [f"{command} {'/'.join(a.option_strings) or a.dest}"
               for command, a in _actions(build_parser())
               if a.help != argparse.SUPPRESS and not (a.help or "").strip()]
    assert not missing, missing


def test_each_meaning_has_its_own_flag():
    """--preset meant a scale, a recipe, a data preset and a model size."""
    flags = {command: {s for a in group for s in a.option_strings if a.help != argparse.SUPPRESS}
             for command, group in _by_command(build_parser()).items()}
    assert "--scale" in flags["lfid experiment"]
    assert {"--recipe", "--model-size"} <= flags["lfid train"]
    assert "--data-preset" in flags["lfid data build"]
    assert not any("--preset" in shown for shown in flags.values())


def _by_command(parser) -> dict:
    out: dict = {}
    for command, action in _actions(parser):
        out.setdefault(command, []).append(action)
    return out


@pytest.mark.parametrize("argv, dest, value", [
    (["experiment", "exp1", "--preset", "paper"], "scale", "paper"),
    (["data", "build", "--preset", "cpu-lfd"], "data_preset", "cpu-lfd"),
    (["train", "--train-data", "x", "--preset", "paper"], "recipe", "paper"),
])
def test_old_spellings_work_for_a_release_with_a_notice(argv, dest, value, capsys):
    args = build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    notice = capsys.readouterr().err.strip()
    assert notice.count("\n") == 0 and "--preset is now" in notice
    if argv[0] == "train":
        assert args.model_size == "paper"


def test_flags_from_the_configs_reach_the_configs():
    from lfid.cli_flags import config_values
    from lfid.cli import DATA_FLAGS, TRAIN_FLAGS

    args = build_parser().parse_args(["train", "--train-data", "x", "--lr", "0.5",
                                      "--no-balanced", "--warmup", "0"])
    assert config_values(args, TRAIN_FLAGS) == {"lr": 0.5, "balanced": False, "warmup": 0.0}
    args = build_parser().parse_args(["data", "build", "--actions", "300", "--near-sigma", "0.1"])
    assert config_values(args, DATA_FLAGS) == {"num_actions": 300, "near_sigma": 0.1}


def test_data_build_offers_no_split_it_refuses():
    done = subprocess.run([sys.executable, "-m", "lfid.cli", "data", "build", "--help"],
                          capture_output=True, text=True, check=True)
    assert "all" not in re.search(r"--split \{([^}]*)\}", done.stdout).group(1)
    refused = subprocess.run([sys.executable, "-m", "lfid.cli", "data", "build", "--split", "all"],
                             capture_output=True, text=True)
    assert refused.returncode == 2 and "invalid choice" in refused.stderr
