"""Whatever comes from outside is data: hypothesis mutates every file of an
exported folder, archived results.json and record.json files, an experiment
file and command lines, and every case must end in success or in exit code 2
with one line naming the problem, never a traceback, and nothing written
outside the output folder.

The examples are bounded and derandomized (a fixed seed), so the suite runs
the same cases on every machine, within its time budget.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfid.errors import LfidError

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "results" / "demo-cpu-cnn"
FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

# Any JSON value, small: what a hand edit or a corrupted file puts in a key.
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2 ** 63, 2 ** 63) | st.floats(allow_nan=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=6)


def _paths(node, prefix=()) -> list:
    """Every key path of a JSON tree (lists by index), the root included."""
    found = [prefix]
    if isinstance(node, dict):
        for key, value in node.items():
            found += _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for index, value in enumerate(node[:4]):  # a few items of long lists
            found += _paths(value, prefix + (index,))
    return found


@st.composite
def json_mutation(draw, document):
    """(the document changed at one place, a description): a value replaced,
    a key removed, or a key added."""
    paths = _paths(document)
    path = draw(st.sampled_from(paths))
    kind = draw(st.sampled_from(["replace", "remove", "add"]))
    data = json.loads(json.dumps(document))
    value = draw(JSON_VALUES)
    if not path:
        return (value if kind == "replace" else data), f"{kind} the root"
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if kind == "replace":
        parent[last] = value
    elif kind == "remove":
        del parent[last]
    elif isinstance(parent, dict):
        parent[draw(st.text(min_size=1, max_size=6))] = value
    else:
        parent.append(value)
    return data, f"{kind} {'/'.join(map(str, path))}"


def _run_cli(argv) -> tuple:
    """(exit code, stderr) of `lfid ARGV` run in this process."""
    from lfid.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as stop:  # argparse's own exit
            code = stop.code
    return code, err.getvalue()


def _one_sentence_or_success(code, stderr, case) -> None:
    assert code in (0, 2), (case, code, stderr)
    assert "Traceback" not in stderr, (case, stderr)
    if code == 2:
        lines = [l for l in stderr.strip().splitlines() if not l.startswith("lfid: note:")]
        assert len(lines) == 1 and lines[0].startswith("lfid"), (case, stderr)


def _files(folder: Path) -> set:
    return {p.relative_to(folder) for p in folder.rglob("*")}


# -- exported folders ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def exported(tiny_data, tmp_path_factory):
    """A tiny ViT run exported (lfid export): the pristine folder."""
    from lfid.export import export_run
    from lfid.train import TrainConfig, train

    home = tmp_path_factory.mktemp("fuzz-home")
    run = home / "store" / "runs" / "vit-fuzz"
    train(TrainConfig(train_data=str(tiny_data["train"]), test_data=str(tiny_data["dev"]),
                      max_steps=2, batch_size=8), run, progress=False)
    return export_run(run, home / "export")


FILE_MUTATIONS = st.sampled_from(["delete", "truncate", "garble", "json"])


@FUZZ
@given(data=st.data())
def test_every_file_of_an_exported_folder_mutated_loads_or_is_refused_in_one_sentence(
        exported, data):
    import torch

    from lfid.hub import HASHED
    from lfid.runs import load_model

    names = sorted(p.name for p in exported.iterdir())
    name = data.draw(st.sampled_from(names))
    kind = data.draw(FILE_MUTATIONS)
    rehash = data.draw(st.booleans())  # a stranger who records the new hashes
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch) / "export"
        shutil.copytree(exported, folder)
        target = folder / name
        raw = target.read_bytes()
        if kind == "delete":
            target.unlink()
        elif kind == "truncate":
            target.write_bytes(raw[:data.draw(st.integers(0, max(0, len(raw) - 1)))])
        elif kind == "garble":
            at = data.draw(st.integers(0, len(raw) - 1))
            target.write_bytes(raw[:at] + bytes([raw[at] ^ 0x5A]) + raw[at + 1:])
        elif name.endswith(".json"):
            changed, _ = data.draw(json_mutation(json.loads(raw)))
            target.write_text(json.dumps(changed))
        if rehash and (folder / "lfid_export.json").is_file():
            try:
                manifest = json.loads((folder / "lfid_export.json").read_text())
                from lfid.files import sha256_file

                manifest["files"] = {n: sha256_file(folder / n) for n in HASHED
                                     if (folder / n).is_file()}
                (folder / "lfid_export.json").write_text(json.dumps(manifest))
            except (ValueError, TypeError, AttributeError):
                pass  # a manifest already garbled stays so
        before = _files(Path(scratch))
        case = (name, kind, rehash)
        try:
            model, config = load_model(folder)
        except LfidError as error:
            assert "\n" not in str(error), case
        else:  # what loads must score: the model and its configs agree
            side = int(model.image_size)
            with torch.no_grad():
                assert model(torch.zeros(2, 3, side, side)).shape == (2,), case
        assert _files(Path(scratch)) == before, case  # loading writes nothing


# -- results.json and record.json given to lfid compare and lfid report ------------------------

def _archived_results() -> list:
    return sorted(ARCHIVE.glob("evaluations/*/results.json"))


@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_a_mutated_results_json_given_to_compare_gives_a_figure_or_one_sentence(data):
    files = _archived_results()
    first, second = files[0], files[1]
    changed, how = data.draw(json_mutation(json.loads(first.read_text())))
    with tempfile.TemporaryDirectory() as scratch:
        mutated = Path(scratch) / "results.json"
        mutated.write_text(json.dumps(changed))
        before = _files(Path(scratch))
        code, stderr = _run_cli(["compare", mutated, "--against", second])
        _one_sentence_or_success(code, stderr, how)
        assert _files(Path(scratch)) == before, how


@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_a_mutated_record_given_to_report_and_compare_gives_output_or_one_sentence(data):
    record = json.loads((ARCHIVE / "record.json").read_text())
    changed, how = data.draw(json_mutation(record))
    with tempfile.TemporaryDirectory() as scratch:
        # The archive's evaluations beside the mutated record, as `lfid archive` lays it out.
        folder = Path(scratch) / "archive"
        shutil.copytree(ARCHIVE / "evaluations", folder / "evaluations")
        (folder / "record.json").write_text(json.dumps(changed))
        out = Path(scratch) / "out"
        out.mkdir()
        before = _files(folder)
        code, stderr = _run_cli(["report", folder / "record.json", "--out", out / "report.md"])
        _one_sentence_or_success(code, stderr, how)
        code, stderr = _run_cli(["compare", f"{folder / 'record.json'}:vit", "--against",
                                 f"{folder / 'record.json'}:random"])
        _one_sentence_or_success(code, stderr, how)
        assert _files(folder) == before, how  # only OUT was written


# -- experiment files ---------------------------------------------------------------------------

@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_a_mutated_experiment_file_loads_or_is_refused_in_one_sentence(data):
    from lfid.experiment.spec import load_experiment

    document = yaml.safe_load((ROOT / "configs" / "experiments" / "demo.yaml").read_text())
    changed, how = data.draw(json_mutation(document))
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "mutated.yaml"
        path.write_text(yaml.safe_dump(changed))
        try:
            load_experiment(str(path))
        except LfidError as error:
            assert "\n" not in str(error), how


# -- command lines -------------------------------------------------------------------------------

TOKENS = st.sampled_from(["--against", "--resamples", "--out", "--overwrite", "--push",
                          "--evaluations", "--seed", "--name", "-1", "0", "abc", "x:y", "",
                          "--bogus", "hf:", "hf:a/b", ".", "..", "/", "1e9", "--help-not"])


@settings(FUZZ, max_examples=150)
@given(command=st.sampled_from(["compare", "export", "report", "merge", "archive"]),
       tokens=st.lists(TOKENS, max_size=6))
def test_any_command_line_runs_or_is_refused_in_one_line(command, tokens):
    with tempfile.TemporaryDirectory() as scratch:
        before = _files(Path(scratch))
        with contextlib.chdir(scratch):
            code, stderr = _run_cli([command, *tokens])
        _one_sentence_or_success(code, stderr, (command, tokens))
        # Nothing appears in the working folder but what a command was told to write.
        written = _files(Path(scratch)) - before
        allowed = {Path(t) for t in tokens}
        assert all(any(p == a or a in p.parents for a in allowed) for p in written), written
