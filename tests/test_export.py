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
    assert manifest["run"] == "vit-tiny" and len(manifest["weights_sha256"]) == 64
    assert set(manifest["data_hashes"]) == {"train", "test"}
    assert manifest["code_version"]["lfid"]
    stored = json.loads((trained["eval"] / "results.json").read_text())
    exported = json.loads((out / "evaluations.json").read_text())
    assert [e["auccess"] for e in exported] == [stored["auccess"]]
    assert exported[0]["tasks"] == stored["tasks"]
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlibrary_name: lfid\n") and "84.16 ± 0.30 (paper Tables 1, 4)" \
        in card and f"{stored['auccess']:.2f}" in card
    # The rebuild of a run made by `lfid train`: every setting spelled out, as the parser reads it.
    from lfid.cli import build_parser

    line = next(l for l in card.splitlines() if l.startswith("lfid train "))
    args = build_parser().parse_args(line.split("  #")[0].split()[1:])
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
    _same_results(stored, json.loads((tmp_path / "hub" / "results.json").read_text()))
    with pytest.raises(LfidError) as missing:
        resolve_run("hf:lab/not-downloaded")
    assert str(missing.value) == (
        "lab/not-downloaded is not in the local Hugging Face cache; download it first with "
        "`huggingface-cli download lab/not-downloaded`.")


def test_a_tampered_or_mismatched_export_is_refused_in_one_sentence(trained, tmp_path):
    from lfid.export import load_export

    out = tmp_path / "export"
    _export(trained, out)
    load_export(out)  # as written, it loads
    weights = out / "model.safetensors"
    original = weights.read_bytes()
    tampered = bytearray(original)
    tampered[-1] ^= 0xFF  # one bit pattern of the last tensor's last byte
    weights.write_bytes(bytes(tampered))
    with pytest.raises(LfidError, match="do not match the hash"):
        load_export(out)
    weights.write_bytes(original)
    config = json.loads((out / "config.json").read_text())
    config["name"] = "swin"  # another family: none of the weights' names fit it
    (out / "config.json").write_text(json.dumps(config))
    with pytest.raises(LfidError, match="do not fit the model its config.json describes") \
            as refused:
        load_export(out)
    assert "\n" not in str(refused.value)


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
