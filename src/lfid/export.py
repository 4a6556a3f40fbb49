"""Sharing trained runs: a run exported as a self-contained folder in the
Hugging Face Hub's model layout, which loads without unpickling anything.

``lfid export RUN OUT`` writes:

- ``model.safetensors``: the model's weights (safetensors: tensors and a
  JSON header, no code);
- ``config.json``: the construction config (``model.lfid_config``: what
  ``lfid.models.rebuild`` needs), checked against its family's schema;
- ``training_config.json`` and ``data_config.json``: the run's TrainConfig
  (its datasets named by folder, never by local path) and the configs of the
  datasets it was trained and tested on, each with its SHA-256;
- ``evaluations.json``: the evaluations of this run, wherever ``lfid
  evaluate`` or an experiment wrote them (or given), each with AUCCESS,
  per-template AUCCESS, per-task records and the protocol's settings;
- ``lfid_export.json``: the manifest: the format, lfid's version and commit,
  the SHA-256 of every file above, the run's name;
- ``README.md``: a model card (``huggingface_hub.ModelCard``) whose metadata
  carries the evaluations as ``model-index`` results.

Export writes only what it owns: OUT must not exist, be an empty folder, or
be an earlier lfid export holding nothing but its own files, which
``overwrite`` replaces atomically (the new folder is written beside it, then
swapped in). Nothing is left behind when an export fails. ``push_export``
publishes a folder with ``huggingface_hub.HfApi``; every command that takes
a run takes such a folder too, or ``hf:OWNER/NAME``, a Hub repo resolved
through the local Hugging Face cache (offline once downloaded).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Optional, Sequence

from lfid.checkpoints import checkpoint_path, load_checkpoint, scored_weights
from lfid.errors import LfidError
from lfid.files import read_json, sha256_file, write_json_atomic
from lfid.hub import (CARD, CONFIG, DATA, EVALUATIONS, FORMAT, HASHED, MANIFEST, TRAINING, WEIGHTS,
                      download_command, is_export, read_manifest, upload_command)
from lfid.results_file import EXPORTED, RESULTS_NAME, check_results, read_results
from lfid.version import code_version

# Where `lfid evaluate --run RUN` notes each evaluation it wrote of RUN, so
# that `lfid export RUN` finds it wherever it went (one small file each).
EVALUATED = "evaluated"
LICENSE = "mit"  # lfid's; PHYRE (the data) is Apache-2.0
DATASET = "facebookresearch/phyre"
INSTALL = "make setup  # in a clone of lfid at the commit below (README: the two commands)"


def _data_entry(folder: Optional[str]) -> Optional[dict]:
    """A dataset's config, named by its folder's name and the SHA-256 of its
    config.json (never by a local path)."""
    if not folder:
        return None
    config_file = Path(folder) / "config.json"
    return {"folder": Path(folder).name,
            "config_sha256": sha256_file(config_file) if config_file.is_file() else None,
            "config": read_json(config_file)}


def _portable(train: dict) -> dict:
    """The TrainConfig with its datasets named by folder, not by local path."""
    return {k: (Path(v).name if k.endswith("_data") and isinstance(v, str) else v)
            for k, v in train.items()}


def record_evaluation(run: Path, results_file: Path) -> None:
    """Note in ``run``, where it is a run folder of ``lfid train`` (not an
    exported folder or a Hub snapshot, which lfid never writes into), that
    ``results_file`` evaluates it, so that ``lfid export`` finds it."""
    run = Path(run)
    if not run.is_dir() or is_export(run) or not checkpoint_path(run).is_file():
        return
    results_file = Path(results_file).resolve()
    name = hashlib.sha256(str(results_file).encode()).hexdigest()[:16] + ".json"
    write_json_atomic(Path(run) / EVALUATED / name, {"results": str(results_file)})


def _noted_evaluations(run: Path) -> list:
    noted = []
    for note in sorted((Path(run) / EVALUATED).glob("*.json")):
        results = (read_json(note) or {}).get("results")
        if isinstance(results, str) and Path(results).is_file():
            noted.append(Path(results))
    return noted


def is_evaluation_of(results: dict, run: Path, model_config: dict) -> bool:
    """Whether ``results`` scored this run's model (not RAND, MEM or another run)."""
    from lfid.models.registry import is_weights_source
    from lfid.models.schema import clear_weights_sources

    scorer = results.get("scorer") or {}
    # A scored model was rebuilt with its weights sources cleared (an AD's
    # predictor run, a "hub" TimeSformer): compare the configs without them.
    trained = clear_weights_sources(json.loads(json.dumps(model_config)), is_weights_source)
    scored = clear_weights_sources(scorer.get("model"), is_weights_source)
    return (scored == trained and isinstance(scorer.get("run"), str)
            and Path(scorer["run"]).name == Path(run).name)


def run_evaluations(run: Path, model_config: dict) -> list:
    """The evaluations (checked results.json contents) of this run's scorer:
    noted in the run by ``lfid evaluate`` or in its store (``store/eval``,
    the experiments')."""
    store_eval = Path(run).resolve().parent.parent / "eval"
    candidates = _noted_evaluations(run) + sorted(store_eval.glob(f"*/{RESULTS_NAME}"))
    found = []
    for path in dict.fromkeys(p.resolve() for p in candidates):
        results = read_json(path)
        if isinstance(results, dict) and is_evaluation_of(results, run, model_config):
            try:
                found.append(check_results(results, str(path), EXPORTED))
            except LfidError:
                continue  # a broken evaluation in the store is not this export's
    return found


def _evaluation_entry(results: dict) -> dict:
    """What an export keeps of one evaluation: everything but where it ran."""
    scorer = {k: v for k, v in results["scorer"].items() if k not in ("run", "name")}
    keep = ("eval_setup", "fold", "split", "candidates", "auccess", "num_tasks", "solved",
            "per_template", "tasks")
    return {**{k: results.get(k) for k in keep},
            "protocol": {**(results.get("config") or {}), "scorer": scorer}}


def _read_run(run: Path) -> dict:
    """The checkpoint state of a run folder, its model config checked."""
    from lfid.models.registry import checked_config

    if is_export(run):
        raise LfidError(f"{run} is already an exported folder; copy it instead.")
    if not run.is_dir():
        raise LfidError(f"{run} is not a run folder; export a folder written by `lfid train` "
                        f"or `lfid experiment`.")
    if not checkpoint_path(run).is_file():
        raise LfidError(f"No checkpoint in {run}; export a run folder written by `lfid train`.")
    state = load_checkpoint(checkpoint_path(run))
    if not isinstance(state, dict) or not all(
            isinstance(state.get(k), dict) for k in ("model_config", "train_config")):
        raise LfidError(f"The checkpoint in {run} holds no model and training configs; export "
                        f"a run folder written by `lfid train`.")
    checked_config(state["model_config"], f"the model config of {run}")
    return state


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _check_out(run: Path, out: Path, overwrite: bool) -> bool:
    """Whether OUT is an earlier export to replace; refuses, in one sentence,
    any OUT whose replacement could lose what lfid did not write."""
    run_at, out_at = run.resolve(), out.resolve()
    if _inside(out_at, run_at) or _inside(run_at, out_at):
        raise LfidError(f"{out} and the run {run} lie inside one another; export to a folder "
                        f"outside the run.")
    if not out.exists() and not out.is_symlink():
        return False
    if out.is_symlink() or not out.is_dir():
        raise LfidError(f"{out} exists and is not a folder; choose a new folder for the export.")
    present = sorted(p.name for p in out.iterdir())
    if not present:
        return False
    if not is_export(out):
        raise LfidError(f"{out} already holds files that lfid did not write ({present[0]}, ...); "
                        f"choose a new folder for the export.")
    foreign = sorted(set(present) - {*HASHED, MANIFEST, CARD})
    if foreign:
        raise LfidError(f"{out} is an earlier export but also holds {foreign[0]}, which lfid "
                        f"did not write; move it or choose a new folder.")
    if not overwrite:
        raise LfidError(f"{out} holds an earlier lfid export; pass --overwrite to replace it, or "
                        f"choose a new folder.")
    return True


def _made_parents(folder: Path) -> list:
    """Create ``folder``'s missing parents; the ones made (to remove on failure)."""
    missing = []
    for parent in [folder, *folder.parents]:
        if parent.exists():
            break
        missing.append(parent)
    for parent in reversed(missing):
        try:
            parent.mkdir()
        except OSError as error:
            raise LfidError(f"Cannot create {parent} for the export ({error.strerror}); choose "
                            f"another folder.") from None
    return missing


def _normal_modes(folder: Path) -> None:
    """Files 0644 and the folder 0755, less the umask (mkstemp and mkdtemp make them private)."""
    umask = os.umask(0)
    os.umask(umask)
    for path in folder.iterdir():
        path.chmod(0o644 & ~umask)
    folder.chmod(0o755 & ~umask)


def export_run(run: Path, out: Path, evaluations: Sequence[Path] = (),
               command: Optional[str] = None, overwrite: bool = False) -> Path:
    """Write ``run`` (a folder of ``lfid train``) as an exported folder at
    ``out``; ``evaluations``: results.json files or evaluation folders of this
    run (default: every one found, ``run_evaluations``). ``overwrite``
    replaces an earlier export at ``out``, atomically."""
    run, out = Path(run), Path(out)
    state = _read_run(run)
    results = [read_results(f, EXPORTED) for f in evaluations] \
        or run_evaluations(run, state["model_config"])
    for file, one in zip(evaluations, results):  # the given ones must be of this run
        if not is_evaluation_of(one, run, state["model_config"]):
            raise LfidError(f"{file} is an evaluation of {one['scorer']['name']!r:.60}, not of the run "
                            f"{run.name}; pass evaluations made with `lfid evaluate --run {run}`.")
    replace = _check_out(run, out, overwrite)
    made = _made_parents(out.parent)
    staging = None
    try:
        staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.",
                                        suffix=".lfid-partial"))
        _write_export(staging, state, run, [_evaluation_entry(r) for r in results], command)
        _normal_modes(staging)
        _swap_in(staging, out, replace)
        staging = None
    except OSError as error:
        raise LfidError(f"The export to {out} failed ({error.strerror or error}); nothing was "
                        f"written.") from None
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
            for parent in made:
                try:
                    parent.rmdir()
                except OSError:
                    break
    return out


def _swap_in(staging: Path, out: Path, replace: bool) -> None:
    """Move the written folder to ``out``; an earlier export there is moved
    aside first and removed only once the new one is in place."""
    if not replace:
        os.rename(staging, out)  # fails, changing nothing, if OUT appeared meanwhile
        return
    aside = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".lfid-old"))
    aside.rmdir()
    os.rename(out, aside)
    try:
        os.rename(staging, out)
    except OSError:
        os.rename(aside, out)
        raise
    shutil.rmtree(aside)


def _write_export(folder: Path, state: dict, run: Path, entries: list,
                  command: Optional[str]) -> None:
    from safetensors.torch import save_file

    # Contiguous copies: safetensors refuses views and tensors that share memory.
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in scored_weights(state).items()}
    save_file(tensors, folder / WEIGHTS, metadata={"format": "pt", "lfid_format": str(FORMAT)})
    train = state["train_config"]
    data = {split: _data_entry(train.get(f"{split}_data")) for split in ("train", "dev", "test")}
    write_json_atomic(folder / CONFIG, {"model_type": "lfid", **state["model_config"]}, indent=1)
    write_json_atomic(folder / TRAINING, _portable(train), indent=1)
    write_json_atomic(folder / DATA, data, indent=1)
    write_json_atomic(folder / EVALUATIONS, entries, indent=1)
    manifest = {"format": FORMAT, "code_version": code_version(),
                "trained_with": state.get("code_version"), "run": run.name,
                "files": {name: sha256_file(folder / name) for name in HASHED},
                "data_hashes": {k: v["config_sha256"] for k, v in data.items() if v},
                "steps": state.get("step")}
    write_json_atomic(folder / MANIFEST, manifest, indent=1)
    card = model_card(state, data, entries, manifest, command or experiment_command(run))
    (folder / CARD).write_text(card)


def push_export(folder: Path, repo: str, private: bool = False) -> str:
    """Publish an exported folder as the Hub model repo ``repo`` (created if
    missing) with ``huggingface_hub.HfApi``; the commit's URL."""
    from huggingface_hub import HfApi

    folder = Path(folder)
    read_manifest(folder)  # an exported folder, of this format
    api = HfApi()
    try:
        api.create_repo(repo, repo_type="model", private=private, exist_ok=True)
        commit = api.upload_folder(repo_id=repo, folder_path=str(folder), repo_type="model",
                                   commit_message=f"lfid export of {folder.name}")
    except Exception as error:  # network, authentication, permissions: huggingface_hub's errors
        first = (str(error).strip().splitlines() or [""])[0][:160]
        raise LfidError(f"Could not upload {folder} to {repo} ({type(error).__name__}: {first}); "
                        f"log in with `hf auth login` and retry, or run "
                        f"`{upload_command(repo, folder)}`.") from None
    return str(getattr(commit, "commit_url", commit))


def _published_row(train: dict, model: dict) -> Optional[str]:
    """The row of the published tables this model family stands for."""
    name, frames = model["name"], train.get("num_frames", 1)
    if name == "timesformer":
        return "TimeSformer, 1 frame" if frames == 1 else f"TimeSformer, {frames} simulator frames"
    return {"vit": "ViT", "swin": "Swin", "beit": "BEiT", "dqn": "DQN"}.get(name)


def _protocol_note(entry: dict) -> Optional[str]:
    """Why a figure is not on PHYRE's full protocol (every task of the fold's
    split, 10,000 candidates), or None where it is."""
    from lfid.tasks import get_fold

    try:
        full = len(get_fold(entry["eval_setup"], entry["fold"]).split(entry["split"]))
    except (LfidError, KeyError, ValueError):
        full = None
    parts = []
    if full is not None and entry["num_tasks"] < full:
        parts.append(f"{entry['num_tasks']} of the split's {full} tasks")
    if entry["candidates"] != 10_000:
        parts.append(f"{entry['candidates']:,} candidates a task, not 10,000")
    return ", ".join(parts) or None


def model_card(state: dict, data: dict, evaluations: list, manifest: dict,
               command: Optional[str]) -> str:
    """The README.md of an export (``huggingface_hub.ModelCard``): metadata
    the Hub reads (license, datasets, tags, ``model-index`` with every
    evaluation), then what the model is, how it was trained, its results
    beside the published ones, and the commands that rebuild it."""
    from huggingface_hub import EvalResult, ModelCard, ModelCardData

    from lfid.published import PUBLISHED

    train, model = state["train_config"], state["model_config"]
    name, frames = model["name"], train.get("num_frames", 1)
    what = {"image": "the first frame with the action's red ball drawn in (LfI)",
            "clip": f"{frames} simulator frame{'s' if frames > 1 else ''} 1 s apart (LfD, "
                    f"ground-truth dynamics)",
            "scene": "the initial scene and the action as numbers (PHYRE's DQN)"
            }.get(train.get("input"), str(train.get("input")))
    task_type = "video-classification" if train.get("input") == "clip" else "image-classification"
    results = [EvalResult(
        task_type=task_type, task_name="PHYRE action ranking", dataset_type=DATASET,
        dataset_name=f"PHYRE {entry['eval_setup']} fold {entry['fold']}",
        dataset_config=entry["eval_setup"], dataset_split=entry["split"],
        dataset_args={"fold": entry["fold"], "tasks": entry["num_tasks"],
                      "candidates": entry["candidates"]},
        metric_type="auccess", metric_name="AUCCESS", metric_value=round(entry["auccess"], 2))
        for entry in evaluations]
    card_data = ModelCardData(
        license=LICENSE, library_name="lfid", datasets=[DATASET], metrics=["auccess"],
        tags=["phyre", "physical-reasoning", "intuitive-physics", name],
        model_name=f"lfid-{name}-{manifest['run']}", eval_results=results or None)
    commit = (state.get("code_version") or {}).get("git") or "unknown"
    lines = [f"# lfid {name}: {what}", "",
             f"A {name} model (`lfid.models`, preset `{model.get('preset', '-')}`) that scores "
             f"P(success | action) for PHYRE's tasks from {what}. Trained with lfid "
             f"{manifest['code_version'].get('lfid')} (commit {commit}), run "
             f"`{manifest['run']}`. lfid is MIT-licensed; PHYRE, whose tasks it learned from, is "
             f"Apache-2.0.", "", "## Training", ""]
    lines += [f"- {key}: {train[key]}" for key in ("max_steps", "epochs", "batch_size", "lr",
                                                   "lr_min", "warmup", "augment", "seed")
              if key in train]
    for split, entry in data.items():
        if entry:
            cfg = entry["config"] or {}
            lines.append(f"- {split} data: `{entry['folder']}` ({cfg.get('eval_setup', '?')} "
                         f"fold {cfg.get('fold', '?')}, {len(cfg.get('tasks') or [])} tasks; "
                         f"config SHA-256 {str(entry['config_sha256'])[:12]})")
    row = _published_row(train, model)
    lines += ["", "## Results (AUCCESS)", "",
              "| setup | fold | split | tasks x candidates | ours | published (paper scale) |",
              "|---|---|---|---|---|---|"]
    notes = []
    for entry in evaluations:
        published = PUBLISHED[row].text(entry["eval_setup"]) if row else "–"
        lines.append(f"| {entry['eval_setup']} | {entry['fold']} | {entry['split']} | "
                     f"{entry['num_tasks']} x {entry['candidates']} | {entry['auccess']:.2f} | "
                     f"{published} |")
        note = _protocol_note(entry)
        if note:
            notes.append(f"- {entry['eval_setup']} fold {entry['fold']}: a subset of PHYRE's "
                         f"protocol ({note}), so it does not stand beside the published "
                         f"figures, which rank 10,000 candidates on every test task.")
    if not evaluations:
        lines.append("| – | – | – | – | not evaluated | – |")
    lines += ["", *notes] if notes else []
    setup = evaluations[0]["eval_setup"] if evaluations else "ball_within_template"
    fold = evaluations[0]["fold"] if evaluations else 0
    lines += ["", "## Use", "", "```bash", INSTALL,
              f"{download_command('OWNER/NAME')}  # this repo, into the local Hugging Face cache",
              f"lfid evaluate --run hf:OWNER/NAME --eval-setup {setup} --fold {fold}",
              "```", "", "## Rebuild", "", "```bash", INSTALL]
    lines += [_data_command(entry) for entry in data.values() if entry]
    lines += [command or _train_command(train), "```", ""]
    content = f"---\n{card_data.to_yaml()}\n---\n\n" + "\n".join(lines)
    return str(ModelCard(content))


def _data_command(entry: dict) -> str:
    """The `lfid data build` line that rebuilds one dataset from its config."""
    cfg = entry.get("config") or {}
    parts = ["lfid data build", f"--eval-setup {cfg.get('eval_setup')}",
             f"--fold {cfg.get('fold')}", f"--split {cfg.get('split')}"]
    if cfg.get("tasks"):
        parts.append(f"--task-ids {','.join(cfg['tasks'])}")
    flags = {"num_actions": "actions", "positives": "positives", "negatives": "negatives",
             "resolution": "resolution", "frames": "frames", "seed": "seed",
             "near_solved": "near-solved", "near_sigma": "near-sigma"}
    parts += [f"--{flag} {cfg[key]}" for key, flag in flags.items() if cfg.get(key) is not None]
    degraded = "  # degraded clips: build them with the experiment" if cfg.get("degradation") else ""
    return " ".join(parts) + f" --out {entry['folder']}{degraded}"


def experiment_command(run: Path) -> Optional[str]:
    """`lfid experiment ...` that made ``run``, where an experiment record of
    its home (``<home>/experiments/*/record.json``) lists it; else None."""
    from lfid.experiment.spec import SHORT  # the runner's names, read only here

    home = Path(run).resolve().parent.parent.parent
    for path in sorted((home / "experiments").glob("*/record.json")):
        record = read_json(path) or {}
        for row in record.get("records", []):
            if row.get("run") and Path(row["run"]).resolve() == Path(run).resolve():
                setup = SHORT.get(row["eval_setup"], row["eval_setup"])  # within, 2b-cross, ...
                tune = " --tune" if record.get("tested_on") == "dev" else ""
                return (f"lfid experiment {record['experiment']['name']} --scale "
                        f"{record['scale']['name']} --setups {setup} --folds {row['fold']}{tune}"
                        f"{_families_flag(record)}  # cell {row['cell']}")
    return None


def _families_flag(record: dict) -> str:
    """`--families X` where the record's family set is not its scale's default
    (records made before family sets trained the models as named)."""
    from lfid.experiment.spec import SCALES, recorded_families

    if record["experiment"].get("keep_models"):  # its models ran as named under any set
        return ""
    families = recorded_families(record["scale"])
    scale = SCALES.get(record["scale"]["name"])
    return "" if scale is None or scale.families == families else f" --families {families}"


def _train_command(train: dict) -> str:
    """An `lfid train` line that sets every field of this run's TrainConfig
    (so no recipe default can differ), its data built first with the
    configs in data_config.json."""
    model_config = train.get("model_config") or {}
    parts = ["lfid train", f"--model {train['model']}"]
    if model_config.get("preset"):
        parts.append(f"--model-size {model_config['preset']}")
    for key, value in train.items():
        if key in ("dev_data", "test_data") and value:
            parts.append(f"--{key.replace('_', '-')} {Path(value).name}")
        if key.endswith("_data") or key in ("model", "model_config"):
            continue
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + key.replace("_", "-"))
        elif value is None:
            if key == "grad_clip":
                parts.append(f"{flag} none")
        else:
            parts.append(f"{flag} {value}")
    data = Path(str(train.get("train_data") or "DATA")).name
    return " ".join(parts) + f" --train-data {data}"
