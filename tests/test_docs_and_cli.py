"""What the docs and the command line promise: the layout names every
module, nothing cites a file the repository lacks, every flag has help, old
spellings still work with a notice, and `--help` offers nothing the command
then refuses."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lfid
from lfid.cli.parsing import COMMANDS, option_help, parse
from lfid.errors import LfidError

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


def test_every_option_has_help():
    missing = [f"lfid {' '.join(c.words)} --{name}" for c in COMMANDS
               for name, text in option_help(c.options).items() if not (text or "").strip()]
    assert not missing, missing


def test_each_meaning_has_its_own_flag():
    """--preset meant a scale, a recipe, a data preset and a model size."""
    flags = {" ".join(c.words): set(option_help(c.options)) for c in COMMANDS}
    assert "scale" in flags["experiment"]
    assert {"recipe", "model_size"} <= flags["train"]
    assert "data_preset" in flags["data build"]
    assert not any("preset" in shown for shown in flags.values())


@pytest.mark.parametrize("argv, dest, value", [
    (["experiment", "exp1", "--preset", "paper"], "scale", "paper"),
    (["data", "build", "--preset", "cpu-lfd"], "data_preset", "cpu-lfd"),
    (["train", "--train-data", "x", "--preset", "paper"], "recipe", "paper"),
])
def test_old_spellings_work_for_a_release_with_a_notice(argv, dest, value, capsys):
    _, args = parse(argv)
    assert getattr(args, dest) == value
    notice = capsys.readouterr().err.strip()
    assert notice.count("\n") == 0 and "--preset is now" in notice
    if argv[0] == "train":
        assert args.model_size == "paper"


def test_flags_from_the_configs_reach_the_configs():
    from lfid.cli.options import DATA_FIELDS, TRAIN_FIELDS, flag_values

    _, args = parse(["train", "--train-data", "x", "--lr", "0.5", "--no-balanced",
                     "--warmup", "0"])
    assert flag_values(args, TRAIN_FIELDS) == {"lr": 0.5, "balanced": False, "warmup": 0.0}
    _, args = parse(["data", "build", "--actions", "300", "--near-sigma", "0.1"])
    assert flag_values(args, DATA_FIELDS) == {"num_actions": 300, "near_sigma": 0.1}


def test_a_yaml_file_of_options_works_where_flags_do(tmp_path):
    """--config FILE: its keys are the command's options; a flag given goes
    over the file's value; the file's values pass the flags' own checks."""
    options = tmp_path / "train.yaml"
    options.write_text("train-data: runs/data\nlr: 0.5\naugment: false\nmax_steps: 7\n")
    _, args = parse(["train", "--config", str(options), "--max-steps", "9"])
    assert (args.train_data, args.lr, args.augment, args.max_steps) == (
        Path("runs/data"), 0.5, False, 9)
    experiment = tmp_path / "experiment.yaml"
    experiment.write_text("pretrained: [vit=hub, timesformer=none]\ndry_run: true\n"
                          "folds: '0,1'\nslurm: gpu\n")
    _, args = parse(["experiment", "exp1", "--config", str(experiment)])
    assert (args.pretrained, args.dry_run, args.folds, args.slurm) == (
        ("vit=hub", "timesformer=none"), True, "0,1", "gpu")
    for text, words in (("lr: fast\n", "--lr"), ("bogus: 1\n", "'bogus' is not an option"),
                        ("augment: 3\n", "true or false"), ("[1, 2]\n", "mapping"),
                        ("lr: [\n", "not valid YAML")):
        options.write_text(text)
        with pytest.raises(LfidError, match=re.escape(words)):
            parse(["train", "--train-data", "x", "--config", str(options)])


def test_a_bad_command_line_is_answered_in_one_line():
    for argv, words in ((["train", "--train-data", "x", "--lr", "fast"], "--lr"),
                        (["train"], "--train-data"),
                        (["evaluate", "--fold", "12"], "--fold"),
                        (["evaluate", "--workers", "0"], "--workers takes a positive"),
                        (["evaluate", "--bogus"], "--bogus"),
                        (["frobnicate"], "not an lfid command"),
                        (["cache", "frob"], "build, info"),
                        (["experiment", "exp1", "[--scale", "cpu|paper]", "[--folds", "0,1]"],
                         "Unrecognized options")):
        # stdout elsewhere than a terminal, as in a script or CI (tyro then draws in ASCII).
        with pytest.raises(LfidError) as raised, contextlib.redirect_stdout(io.StringIO()):
            parse(argv)
        message = str(raised.value)
        assert words in message and "\n" not in message, message
        assert not any(rule in message for rule in ("│", "───", "---")), message


def test_every_command_the_docs_give_parses():
    """The lfid command lines in the README's and docs' shell blocks (those
    without placeholders) are ones the parser takes."""
    words = {c.words[0] for c in COMMANDS}
    checked = []
    for source in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]:
        for block in re.findall(r"```(?:bash|sh)\n(.*?)```", source.read_text(), re.S):
            for line in block.replace("\\\n", " ").splitlines():
                command = line.strip().removeprefix("$ ").split("  #")[0].strip()
                argv = command.split()
                if (len(argv) < 2 or argv[0] != "lfid" or argv[1] not in words
                        or any(mark in command for mark in ("[", "|", "<", "..."))):
                    continue
                try:
                    parse(argv[1:])
                except SystemExit:  # --help
                    pass
                checked.append(command)
    assert len(checked) >= 20, checked


def test_flags_that_may_stand_alone():
    assert parse(["experiment", "exp1", "--ray"])[1].ray == "auto"
    assert parse(["experiment", "exp1", "--ray", "10.0.0.1:6379"])[1].ray == "10.0.0.1:6379"
    assert parse(["experiment", "exp1", "--slurm", "--dry-run"])[1].slurm == ""


def test_data_build_offers_no_split_it_refuses():
    done = subprocess.run([sys.executable, "-m", "lfid.cli", "data", "build", "--help"],
                          capture_output=True, text=True, check=True)
    assert "all" not in re.search(r"--split \{([^}]*)\}", done.stdout).group(1)
    refused = subprocess.run([sys.executable, "-m", "lfid.cli", "data", "build", "--split", "all"],
                             capture_output=True, text=True)
    assert refused.returncode == 2 and "invalid choice" in refused.stderr


def _makefile_base() -> set:
    """The package names of the Makefile's BASE line."""
    base_line = re.search(r"^BASE := (.+)$", (REPO / "Makefile").read_text(), re.M).group(1)
    return {re.split(r"[<>=]", name.strip("'"))[0].lower() for name in base_line.split()}


def _installed_closure(names) -> set:
    """The installed distributions ``names`` need, transitively (markers
    evaluated here, extras left out), lower-case with dashes."""
    import importlib.metadata as metadata

    from packaging.requirements import Requirement

    seen, stack = set(), list(names)
    while stack:
        name = stack.pop().lower().replace("_", "-")
        if name in seen:
            continue
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue
        seen.add(name)
        for text in requires:
            requirement = Requirement(text)
            if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
                stack.append(requirement.name)
    return seen


def test_the_two_installs_beside_each_other_share_only_the_base():
    """`make` runs pip for torch and pip for lfid's other dependencies at
    once in one venv: no package may be in both (two pips writing one
    package's files), unless the base installed it before either."""
    import tomllib

    makefile = (REPO / "Makefile").read_text()
    torch_line = re.search(r"^TORCH := (.+)$", makefile, re.M).group(1)
    torch_side = _installed_closure(name.split("=")[0] for name in torch_line.split())
    names = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    rest = [re.split(r"[<>=\s]", name)[0] for name in names]
    rest = [name for name in rest if name not in ("torch", "timm")]
    assert "'torch', 'timm'" in makefile.replace('"', "'")  # the recipe leaves out the same two
    base = _installed_closure(_makefile_base())
    shared = (torch_side & _installed_closure(rest)) - base
    assert "torch" in torch_side and "matplotlib" in _installed_closure(rest)
    assert not shared, shared


def test_lfid_setup_imports_only_the_packages_make_installs_before_torch():
    """`make` builds the simulator's venv (`lfid setup` from the source tree)
    while torch installs, on the Makefile's base packages alone: of lfid's
    dependencies, the setup command may import only those."""
    import tomllib

    base = _makefile_base()
    names = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    modules = {"pyyaml": "yaml"}
    dependencies = {re.split(r"[<>=\s]", name)[0].lower() for name in names}
    probe = ("import sys\nfrom lfid.cli import main\ntry:\n    main(['setup', '--help'])\n"
             "except SystemExit:\n    pass\nprint(' '.join({m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                         cwd=REPO).stdout.split("\n")[-2].split()
    imported = {d for d in dependencies if modules.get(d, d.replace("-", "_")) in out}
    assert {"numpy", "tyro"} <= imported and imported <= base, (imported, base)


def test_the_scripts_answer_bad_input_in_one_sentence():
    """benchmarks/ and tools/ take flags and paths too: an LfidError is one
    line (lfid.errors.run_script), as on the lfid command line."""
    done = subprocess.run([sys.executable, "benchmarks/bench_loader.py", "/nonexistent/ds"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "bench_loader.py: error: /nonexistent/ds holds no complete dataset (no manifest.json); "
        "build it with `lfid data build`, or finish an interrupted build by running it again."]
    scripts = sorted((REPO / "benchmarks").glob("*.py")) + sorted((REPO / "tools").glob("*.py"))
    entered = [p.name for p in scripts if "sys.exit(run_script(main))" in p.read_text()]
    importing = [p.name for p in scripts if re.search(r"^from lfid", p.read_text(), re.M)]
    assert len(entered) >= 16 and set(importing) <= set(entered)
