"""Sharing runs: a tiny run exported, evaluated from a fresh home by folder and
through the Hugging Face cache with the same results, its files free of
pickle, a tampered or mismatched folder refused in one sentence."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from lfid.errors import LfidError

LFID = [sys.executable, "-m", "lfid.cli"]


@pytest.fixture(scope="module")
def trained(tiny_data, fold0, pool, tmp_path_factory):
    """A tiny ViT run in a home's store, with one evaluation of it there:
    {"home", "run", "eval", "tasks"}."""
    from lfid.evaluate import EvalConfig, evaluate
    from lfid.scoring import ModelScorer
    from lfid.train import TrainConfig, train

    home = tmp_path_factory.mktemp("home")
    run = home / "store" / "runs" / "vit-tiny"
    train(TrainConfig(train_data=str(tiny_data["train"]), test_data=str(tiny_data["dev"]),
                      max_steps=3, batch_size=8), run, progress=False)
    tasks = tuple(fold0.test[:3])
    folder = home / "store" / "eval" / "vit-tiny-within0"
    evaluate(ModelScorer(run), EvalConfig(candidates=60, tasks=tasks), pool, folder,
             progress=False)
    return {"home": home, "run": run, "eval": folder, "tasks": tasks}


def _evaluate(run, out, tasks, env) -> subprocess.CompletedProcess:
    return subprocess.run(LFID + ["evaluate", "--run", str(run), "--task-ids", ",".join(tasks),
                                  "--candidates", "60", "--out", str(out), "--quiet"],
                          env=env, capture_output=True, text=True)


def _same_results(a: dict, b: dict) -> None:
    """Everything an evaluation measured is equal (where it ran and when may differ)."""
    for key in ("auccess", "num_tasks", "solved", "simulations", "per_template", "tasks",
                "candidates", "eval_setup", "fold", "split"):
        assert a[key] == b[key], key


def _export(trained, out) -> None:
    done = subprocess.run(LFID + ["export", str(trained["run"]), str(out)],
                          capture_output=True, text=True, env=dict(os.environ))
    assert done.returncode == 0, done.stderr


def test_an_exported_run_evaluates_the_same_from_a_fresh_home(trained, sim_venv, pool, tmp_path,
                                                             monkeypatch):
    from lfid.evaluate import EvalConfig, evaluate
    from lfid.hub import resolve_run
    from lfid.scoring import ModelScorer

    out = tmp_path / "shared" / "lfid-vit-tiny"
    _export(trained, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["README.md", "config.json", "data_config.json", "evaluations.json", "lfid_export.json",
         "model.safetensors", "training_config.json"])
    # No pickle anywhere: JSON, Markdown and safetensors (an 8-byte header size, then JSON).
    for path in out.iterdir():
        head = path.read_bytes()[:16]
        assert not head.startswith((b"\x80", b"PK\x03\x04")), path.name
    assert out.joinpath("model.safetensors").read_bytes()[8:9] == b"{"
    manifest = json.loads((out / "lfid_export.json").read_text())
    assert manifest["run"] == "vit-tiny" and manifest["format"] == 2
    # Every file lfid reads is hashed; the card (never read) is not.
    assert sorted(manifest["files"]) == sorted(
        ["config.json", "data_config.json", "evaluations.json", "model.safetensors",
         "training_config.json"])
    assert all(len(v) == 64 for v in manifest["files"].values())
    assert set(manifest["data_hashes"]) == {"train", "test"}
    assert manifest["code_version"]["lfid"]
    stored = json.loads((trained["eval"] / "results.json").read_text())
    exported = json.loads((out / "evaluations.json").read_text())
    assert [e["auccess"] for e in exported] == [stored["auccess"]]
    assert exported[0]["tasks"] == stored["tasks"]
    card = (out / "README.md").read_text()
    assert card.startswith("---\n") and "84.16 ± 0.30 (paper Tables 1, 4)" in card \
        and f"{stored['auccess']:.2f}" in card
    # The rebuild of a run made by `lfid train`: every setting spelled out, as the parser reads it.
    from lfid.cli.parsing import parse

    line = next(l for l in card.splitlines() if l.startswith("lfid train "))
    _, args = parse(line.split("  #")[0].split()[1:])
    train_config = json.loads((out / "training_config.json").read_text())
    assert (args.model, args.max_steps, args.batch_size, args.lr, args.augment) == (
        "vit", 3, 8, train_config["lr"], train_config["augment"])

    # Another home, the run's own folders gone: the exported folder alone.
    fresh = tmp_path / "fresh-home"
    moved = tmp_path / "elsewhere"
    shutil.copytree(out, moved)
    env = dict(os.environ, LFID_SIM_VENV=str(sim_venv), LFID_HOME=str(fresh))
    done = _evaluate(moved, tmp_path / "again", trained["tasks"], env)
    assert done.returncode == 0, done.stderr
    _same_results(stored, json.loads((tmp_path / "again" / "results.json").read_text()))

    # The same folder as a Hub repo in the local Hugging Face cache.
    cache = tmp_path / "hf"
    snapshot = cache / "models--lab--lfid-vit-tiny" / "snapshots" / ("a" * 40)
    shutil.copytree(out, snapshot)
    (cache / "models--lab--lfid-vit-tiny" / "refs").mkdir()
    (cache / "models--lab--lfid-vit-tiny" / "refs" / "main").write_text("a" * 40)
    import huggingface_hub.constants

    # The cache huggingface_hub read from $HF_HUB_CACHE at import, pointed at this one.
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    evaluate(ModelScorer("hf:lab/lfid-vit-tiny"), EvalConfig(candidates=60, tasks=trained["tasks"]),
             pool, tmp_path / "hub", progress=False)
    from_hub = json.loads((tmp_path / "hub" / "results.json").read_text())
    _same_results(stored, from_hub)
    # The results name the Hub repo and its revision, not the cache folder.
    assert from_hub["scorer"]["hub"] == {"repo": "lab/lfid-vit-tiny", "revision": "a" * 40}
    assert from_hub["scorer"]["name"] == "vit:hf:lab/lfid-vit-tiny"
    with pytest.raises(LfidError) as missing:
        resolve_run("hf:lab/not-downloaded")
    assert str(missing.value) == (
        "lab/not-downloaded is not in the local Hugging Face cache; download it first with "
        "`hf download lab/not-downloaded`.")


def _rehash(folder) -> None:
    """Record the files' current hashes in the manifest: what a stranger who
    edits an export on purpose would do."""
    from lfid.files import sha256_file

    manifest = json.loads((folder / "lfid_export.json").read_text())
    manifest["files"] = {name: sha256_file(folder / name) for name in manifest["files"]}
    (folder / "lfid_export.json").write_text(json.dumps(manifest))


def _edit_json(folder, name, edit) -> None:
    data = json.loads((folder / name).read_text())
    edit(data)
    (folder / name).write_text(json.dumps(data))


def test_a_tampered_or_mismatched_export_is_refused_in_one_sentence(trained, tmp_path):
    import time

    from lfid.runs import load_export

    out = tmp_path / "export"
    _export(trained, out)
    load_export(out)  # as written, it loads
    pristine = {p.name: p.read_bytes() for p in out.iterdir()}

    def restore():
        for name, data in pristine.items():
            (out / name).write_bytes(data)

    # Any change to a file lfid reads, weights or JSON, is refused by its hash.
    for name in ("model.safetensors", "config.json", "training_config.json", "data_config.json",
                 "evaluations.json"):
        changed = bytearray(pristine[name])
        changed[-2] ^= 0x01
        (out / name).write_bytes(bytes(changed))
        with pytest.raises(LfidError, match=f"{name} in .* does not match the hash"):
            load_export(out)
        (out / name).unlink()
        with pytest.raises(LfidError, match="does not match the hash"):
            load_export(out)
        restore()

    # Edits whose hashes were recorded again: the config is checked before
    # anything is built or read, each refusal one sentence, within seconds.
    hostile = [
        ("config.json", lambda c: c.update(name="swin"), "do not fit the model|training config "
                                                          "names the model"),
        ("config.json", lambda c: c.update(checkpoint_path="/etc/passwd"),
         "'checkpoint_path' is not an option of vit"),
        ("config.json", lambda c: c.update(embed_dim=1048576), "embed_dim of vit is 1048576, "
                                                               "outside its bounds"),
        ("config.json", lambda c: c.update(embed_dim=4096, depth=64),
         "would have 12,889,382,913 parameters"),
        ("config.json", lambda c: c.update(name=5), "names no registered model"),
        ("config.json", lambda c: c.update(depth="2"), "depth of vit must be an integer"),
        ("training_config.json", lambda c: c.update(surprise=1), "'surprise' is not a TrainConfig"),
        ("training_config.json", lambda c: c.pop("train_data"), "lacks the TrainConfig field"),
        ("training_config.json", lambda c: c.update(model="timesformer"),
         "training config names the model"),
        ("training_config.json", lambda c: c.update(input="clip", num_frames=4),
         "takes image input but the training config says 'clip'"),
        ("training_config.json", lambda c: c.update(lr="fast"), "lr must be a number"),
    ]
    for name, edit, message in hostile:
        _edit_json(out, name, edit)
        _rehash(out)
        started = time.monotonic()
        with pytest.raises(LfidError, match=message) as refused:
            load_export(out)
        assert "\n" not in str(refused.value) and time.monotonic() - started < 10
        restore()
    # A weights source nested in a config is cleared, not followed: the
    # model builds from the stored weights without reading "hub" or a path.
    _edit_json(out, "config.json", lambda c: c.update(pretrained=str(tmp_path / "planted.pth")))
    _rehash(out)
    model, _ = load_export(out)
    assert model.lfid_config.get("pretrained") is None
    restore()
    # An export of the former format (the weights alone hashed) is refused.
    _edit_json(out, "lfid_export.json", lambda m: m.update(format=1))
    with pytest.raises(LfidError, match="export of format 1; this lfid reads format 2"):
        load_export(out)


def test_nested_weights_sources_are_cleared_and_configs_checked_at_every_depth():
    """AD's classifier_config is checked against its classifier's schema, and
    a weights source inside it is cleared like a top-level one."""
    from lfid.models.registry import checked_config

    ad = {"name": "ad", "preset": "cpu", "classifier_pretrained": "/somewhere",
          "classifier_config": {"pretrained": "hub", "hidden_size": 64}}
    assert checked_config(ad) == {"name": "ad", "preset": "cpu", "classifier_pretrained": None,
                                  "classifier_config": {"pretrained": None, "hidden_size": 64}}
    with pytest.raises(LfidError, match="'classifier_config.checkpoint_path' is not an option "
                                        "of timesformer"):
        checked_config({**ad, "classifier_config": {"checkpoint_path": "x"}})
    with pytest.raises(LfidError, match="classifier_config.channels of video-resnet must be 4-4"):
        checked_config({"name": "ad", "classifier": "video-resnet",
                        "classifier_config": {"channels": [16, 32]}})


def test_export_never_destroys_what_it_did_not_write(trained, tmp_path):
    """OUT is new, empty, or an earlier export replaced with --overwrite only;
    every refusal is one line and exit code 2, and leaves nothing behind."""
    run = trained["run"]

    def export(*args, cwd=None):
        return subprocess.run(LFID + ["export", str(run), *map(str, args)], capture_output=True,
                              text=True, cwd=cwd)

    def refused(done, message):
        assert done.returncode == 2, done.stderr
        assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "Traceback" not in done.stderr

    users = tmp_path / "users"
    users.mkdir()
    (users / "notes.txt").write_text("mine")
    refused(export(users), "already holds files that lfid did not write (notes.txt")
    assert (users / "notes.txt").read_text() == "mine"
    runs = run.parent  # the parent of RUN: the store's runs, the exported one among them
    before = sorted(p.name for p in runs.iterdir())
    refused(export(runs), "lie inside one another")
    refused(export(run / "inside"), "lie inside one another")
    assert sorted(p.name for p in runs.iterdir()) == before and (run / "checkpoints").is_dir()
    afile = tmp_path / "afile"
    afile.write_text("x")
    refused(export(afile), "exists and is not a folder")
    refused(export(".", cwd=users), "already holds files that lfid did not write")
    text_run = subprocess.run(LFID + ["export", str(afile), str(tmp_path / "x")],
                              capture_output=True, text=True)
    refused(text_run, "is not a run folder")
    other = trained["home"] / "store" / "eval" / "rand-for-export"
    other.mkdir(parents=True, exist_ok=True)
    stored = json.loads((trained["eval"] / "results.json").read_text())
    (other / "results.json").write_text(json.dumps(dict(stored, scorer={"name": "random"})))
    refused(export(tmp_path / "x", "--evaluations", other),
            "is an evaluation of 'random', not of the run vit-tiny")
    # Nothing was left behind by any refusal: no partial folder, no OUT.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "users"]

    # An earlier export: refused without --overwrite, replaced with it.
    out = tmp_path / "shared" / "export"
    assert export(out).returncode == 0
    refused(export(out), "holds an earlier lfid export; pass --overwrite")
    (out / "evaluations.json").write_text("[]")  # damaged: the replacement writes it anew
    done = export(out, "--overwrite")
    assert done.returncode == 0, done.stderr
    from lfid.runs import load_export

    load_export(out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["export"]  # nothing aside left
    # Files a user put into an export are never replaced, --overwrite or not.
    (out / "notes.txt").write_text("mine")
    refused(export(out, "--overwrite"), "also holds notes.txt, which lfid did not write")
    assert (out / "notes.txt").read_text() == "mine"
    # Normal file modes, not mkstemp's private 0600.
    (out / "notes.txt").unlink()
    umask = os.umask(0)
    os.umask(umask)
    assert {oct(p.stat().st_mode & 0o777) for p in out.iterdir()} == {oct(0o644 & ~umask)}


def test_a_failed_export_leaves_nothing_behind(trained, tmp_path, monkeypatch):
    import lfid.export

    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(lfid.export, "model_card", fail)
    out = tmp_path / "new" / "deeper" / "export"
    with pytest.raises(LfidError, match="failed \\(No space left on device\\); nothing was "
                                        "written"):
        lfid.export.export_run(trained["run"], out)
    assert list(tmp_path.iterdir()) == []


def test_the_card_names_the_experiment_that_made_a_run(tmp_path):
    from lfid.export import experiment_command

    run = tmp_path / "home" / "store" / "runs" / "vit-within0-abc"
    run.mkdir(parents=True)
    assert experiment_command(run) is None  # no record lists it: the card gives `lfid train`
    record = tmp_path / "home" / "experiments" / "exp1-cpu" / "record.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({
        "experiment": {"name": "exp1"}, "scale": {"name": "cpu"}, "tested_on": "test",
        "records": [{"cell": "vit", "eval_setup": "ball_cross_template", "fold": 3,
                     "run": str(run)}]}))
    # A record made before family sets trained the models as named, which
    # the cpu scale now does only with --families transformers.
    assert experiment_command(run) == ("lfid experiment exp1 --scale cpu --setups cross "
                                       "--folds 3 --families transformers  # cell vit")
    record.write_text(record.read_text().replace('"name": "cpu"}', '"name": "cpu", "families": "cnn"}'))
    assert experiment_command(run) == (
        "lfid experiment exp1 --scale cpu --setups cross --folds 3  # cell vit")
    # A two-ball setup by the name --setups takes.
    record.write_text(record.read_text().replace("ball_cross_template", "two_balls_cross_template"))
    assert experiment_command(run) == (
        "lfid experiment exp1 --scale cpu --setups 2b-cross --folds 3  # cell vit")


def test_the_plain_flow_exports_its_evaluation_and_a_card_the_hub_reads(trained, tmp_path):
    """`lfid evaluate --run RUN --out ANYWHERE`, then `lfid export RUN`: the
    evaluation is found; the card loads with huggingface_hub's ModelCard,
    its model-index holds it, says it is a subset of PHYRE's protocol, and
    names no local path."""
    from huggingface_hub import ModelCard

    anywhere = tmp_path / "my-evaluations" / "vit"
    done = _evaluate(trained["run"], anywhere, trained["tasks"], dict(os.environ))
    assert done.returncode == 0, done.stderr
    out = tmp_path / "export"
    _export(trained, out)
    entries = json.loads((out / "evaluations.json").read_text())
    mine = json.loads((anywhere / "results.json").read_text())
    assert len(entries) == 2 and mine["auccess"] in [e["auccess"] for e in entries]

    card = ModelCard.load(out / "README.md")
    assert card.data.license == "mit" and card.data.library_name == "lfid"
    assert card.data.datasets == ["facebookresearch/phyre"]
    results = card.data.eval_results
    assert len(results) == 2 and {r.metric_type for r in results} == {"auccess"}
    assert {r.dataset_config for r in results} == {"ball_within_template"}
    assert sorted(r.metric_value for r in results) == sorted(round(e["auccess"], 2)
                                                             for e in entries)
    assert all(r.dataset_args == {"fold": 0, "tasks": 3, "candidates": 60} for r in results)
    text = (out / "README.md").read_text()
    assert "a subset of PHYRE's protocol (3 of the split's" in text
    assert "lfid data build --eval-setup ball_within_template --fold 0 --split train" in text
    assert "make setup" in text and "lfid evaluate --run hf:OWNER/NAME" in text
    # No local path anywhere in the export's text files.
    for name in ("README.md", "training_config.json", "data_config.json", "evaluations.json",
                 "config.json", "lfid_export.json"):
        assert str(tmp_path) not in (out / name).read_text(), name
        assert str(trained["home"]) not in (out / name).read_text(), name


def test_every_hub_command_lfid_prints_exists_in_the_installed_hf(tmp_path):
    """The commands lfid prints and its docs give are the installed
    huggingface_hub's `hf` CLI's (huggingface-cli is gone from it)."""
    import re
    from pathlib import Path

    from lfid.hub import download_command, upload_command

    hf = Path(sys.executable).with_name("hf")
    root = Path(__file__).resolve().parents[1]
    lines = {download_command("lab/repo"), upload_command("lab/repo", "folder"), "hf auth login"}
    for doc in ("README.md", "docs/reference.md"):
        text = (root / doc).read_text()
        assert "huggingface-cli" not in text, doc
        lines |= {m.strip() for m in re.findall(r"^(hf [^#\n]+)", text, flags=re.M)}
    for line in sorted(lines):
        words = line.split()
        command = words[:3] if words[1] == "auth" else words[:2]
        done = subprocess.run([str(hf), *command[1:], "--help"], capture_output=True, text=True)
        assert done.returncode == 0, (line, done.stderr)


def test_push_uploads_the_folder_with_hfapi_and_fails_in_one_sentence(trained, tmp_path,
                                                                      monkeypatch):
    """--push creates the repo and uploads the folder through HfApi (recorded
    here: the test makes no network call); offline, it says how to retry."""
    import huggingface_hub

    from lfid.export import push_export

    out = tmp_path / "export"
    _export(trained, out)
    calls = []
    monkeypatch.setattr(huggingface_hub.HfApi, "create_repo",
                        lambda self, repo, **kw: calls.append(("create", repo, kw)))
    monkeypatch.setattr(huggingface_hub.HfApi, "upload_folder",
                        lambda self, **kw: calls.append(("upload", kw)) or "https://hub/commit/1")
    assert push_export(out, "lab/lfid-vit-tiny") == "https://hub/commit/1"
    assert calls[0] == ("create", "lab/lfid-vit-tiny",
                        {"repo_type": "model", "private": False, "exist_ok": True})
    assert calls[1][1]["repo_id"] == "lab/lfid-vit-tiny"
    assert calls[1][1]["folder_path"] == str(out)
    monkeypatch.undo()
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    done = subprocess.run(LFID + ["export", str(trained["run"]), str(tmp_path / "again"),
                                  "--push", "lab/lfid-vit-tiny"], capture_output=True, text=True,
                          env=env)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "Could not upload" in done.stderr and "hf auth login" in done.stderr
    assert f"hf upload lab/lfid-vit-tiny {tmp_path / 'again'}" in done.stderr


def test_an_evaluation_is_the_runs_own_whatever_weights_source_it_was_trained_from():
    """A serial AD run trained from a predictor run (pretrained: a path) is
    scored rebuilt with that source cleared: its evaluations are still its
    own; RAND's and another run's are not."""
    from lfid.export import is_evaluation_of

    trained = {"name": "ad", "preset": "cpu", "pretrained": "/store/runs/predrnn-x",
               "freeze_predictor": True}
    scored = {"name": "ad", "preset": "cpu", "pretrained": None, "freeze_predictor": True}
    results = {"scorer": {"name": "ad:ad-serial", "run": "/else/ad-serial", "model": scored}}
    assert is_evaluation_of(results, "store/runs/ad-serial", trained)
    assert not is_evaluation_of(results, "store/runs/ad-other", trained)
    assert not is_evaluation_of({"scorer": {"name": "random"}}, "store/runs/ad-serial", trained)
    assert not is_evaluation_of(results, "store/runs/ad-serial", {**trained, "alpha": 2.0})
