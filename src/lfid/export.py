"""Sharing trained runs: a run exported as a self-contained folder in the
Hugging Face Hub's model layout, which loads without unpickling anything.

``lfid export RUN OUT`` writes:

- ``model.safetensors``: the model's weights (safetensors: tensors and a
  JSON header, no code);
- ``config.json``: the construction config (``model.lfid_config``: what
  ``lfid.models.rebuild`` needs);
- ``training_config.json`` and ``data_config.json``: the run's TrainConfig
  and the configs of the datasets it was trained and tested on;
- ``evaluations.json``: the evaluations of the run found in its store (or
  given), each with AUCCESS, per-template AUCCESS, per-task records and the
  protocol's settings;
- ``lfid_export.json``: provenance: the format, lfid's version and commit,
  the SHA-256 of the weights file, the data configs' hashes, the run's name;
- ``README.md``: a model card with the metadata block the Hub reads.

Every file is JSON, Markdown or safetensors, so ``huggingface-cli upload``
can publish the folder as it is, and ``load_export`` reads it back with
``safetensors`` and ``json`` alone. Every command that takes a run takes
such a folder too, or ``hf:OWNER/NAME``, a Hub repo resolved through the
local Hugging Face cache (offline once downloaded).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Optional, Sequence

from lfid.checkpoints import checkpoint_path, load_checkpoint, scored_weights
from lfid.errors import LfidError
from lfid.files import read_json, sha256_file, write_json_atomic
from lfid.hub import (CARD, CONFIG, DATA, EVALUATIONS, FORMAT, MANIFEST, TRAINING, WEIGHTS,
                      export_weights, is_export)
from lfid.version import code_version

def _data_config(folder: Optional[str]) -> Optional[dict]:
    """A dataset's config and the hash that names its folder (NAME-HASH)."""
    if not folder:
        return None
    config = read_json(Path(folder) / "config.json")
    return {"folder": Path(folder).name, "hash": Path(folder).name.rsplit("-", 1)[-1],
            "config": config}


def run_evaluations(run: Path) -> list:
    """The results.json files in the run's store (``store/eval``) whose scorer is this run."""
    store_eval = Path(run).resolve().parent.parent / "eval"
    found = []
    for path in sorted(store_eval.glob("*/results.json")):
        results = read_json(path) or {}
        scored = (results.get("scorer") or {}).get("run")
        if scored and Path(scored).resolve() == Path(run).resolve():
            found.append(path)
    return found


def _evaluation_entry(results: dict) -> dict:
    """What an export keeps of one evaluation: everything but where it ran."""
    scorer = {k: v for k, v in results["scorer"].items() if k not in ("run", "name")}
    keep = ("eval_setup", "fold", "split", "candidates", "auccess", "num_tasks", "solved",
            "per_template", "tasks")
    return {**{k: results[k] for k in keep},
            "protocol": {**results["config"], "scorer": scorer}}


def export_run(run: Path, out: Path, evaluations: Sequence[Path] = (),
               command: Optional[str] = None) -> Path:
    """Write ``run`` (a folder of ``lfid train``) as an exported folder at
    ``out`` (replaced atomically); ``evaluations``: results.json files or
    evaluation folders of this run (default: those in its store)."""
    from safetensors.torch import save_file

    run = Path(run)
    if is_export(run):
        raise LfidError(f"{run} is already an exported folder; copy it instead.")
    state = load_checkpoint(checkpoint_path(run)) if checkpoint_path(run).exists() else None
    if state is None:
        raise LfidError(f"No checkpoint in {run}; export a run folder written by `lfid train`.")
    run_config = read_json(run / "config.json") or state["train_config"]
    files = [Path(e) / "results.json" if Path(e).is_dir() else Path(e) for e in evaluations] \
        or run_evaluations(run)
    results = [read_json(f) for f in files]
    if any(r is None or "tasks" not in r for r in results):
        raise LfidError("An evaluation to export holds no results.json; pass evaluation "
                        "folders of this run.")
    out = Path(out)
    staging = out.with_name(out.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    # Contiguous copies: safetensors refuses views and tensors that share memory.
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in scored_weights(state).items()}
    save_file(tensors, staging / WEIGHTS, metadata={"format": "pt", "lfid_format": str(FORMAT)})
    data = {split: _data_config(run_config.get(f"{split}_data"))
            for split in ("train", "dev", "test")}
    write_json_atomic(staging / CONFIG, {"model_type": "lfid", **state["model_config"]}, indent=1)
    write_json_atomic(staging / TRAINING, state["train_config"], indent=1)
    write_json_atomic(staging / DATA, data, indent=1)
    entries = [_evaluation_entry(r) for r in results]
    write_json_atomic(staging / EVALUATIONS, entries, indent=1)
    manifest = {"format": FORMAT, "code_version": code_version(),
                "trained_with": state.get("code_version"), "run": run.name,
                "weights_sha256": sha256_file(staging / WEIGHTS),
                "data_hashes": {k: v["hash"] for k, v in data.items() if v},
                "steps": state.get("step")}
    write_json_atomic(staging / MANIFEST, manifest, indent=1)
    command = command or experiment_command(run)
    (staging / CARD).write_text(model_card(state, data, entries, manifest, command))
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    return out


def load_export(folder: Path) -> tuple:
    """(model in eval mode on the CPU, TrainConfig) of an exported folder; a
    folder whose weights were changed or do not fit its config is refused in
    one sentence."""
    from lfid.models import rebuild
    from lfid.train_config import TrainConfig

    config, tensors = export_weights(folder)
    try:
        model = rebuild(config)
        model.load_state_dict(tensors)
    except (RuntimeError, KeyError, TypeError) as error:
        first = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
        raise LfidError(f"The weights in {folder} do not fit the model its {CONFIG} describes "
                        f"({first}).") from None
    return model.eval(), TrainConfig(**read_json(Path(folder) / TRAINING))


def model_card(state: dict, data: dict, evaluations: list, manifest: dict,
               command: Optional[str]) -> str:
    """The README.md of an export: the Hub's metadata block, then what the
    model is, how it was trained, its results beside the published ones,
    and the command that rebuilds it."""
    from lfid.report.published import PUBLISHED

    train = state["train_config"]
    model = state["model_config"]
    name = model["name"]
    frames = train.get("num_frames", 1)
    what = {"image": "the first frame with the action's red ball drawn in (LfI)",
            "clip": f"{frames} simulator frame{'s' if frames > 1 else ''} 1 s apart (LfD, "
                    f"ground-truth dynamics)"}.get(train.get("input"), train.get("input"))
    published_row = {"vit": "ViT", "swin": "Swin", "beit": "BEiT"}.get(name)
    if name == "timesformer":
        published_row = ("TimeSformer, 1 frame" if frames == 1
                         else f"TimeSformer, {frames} simulator frames")
    lines = ["---", "library_name: lfid", "tags:", "- phyre", "- physical-reasoning",
             "- intuitive-physics", f"- {name}", "metrics:", "- auccess", "---", "",
             f"# lfid {name}: {what}", "",
             f"A {name} model (`lfid.models`, preset `{model.get('preset', '-')}`) that scores "
             f"P(success | action) for PHYRE-B's `ball` tier from {what}. Trained with lfid "
             f"{manifest['code_version'].get('lfid')} (commit "
             f"{(state.get('code_version') or {}).get('git') or 'unknown'}), run "
             f"`{manifest['run']}`.", "", "## Training", ""]
    lines += [f"- {key}: {train[key]}" for key in ("max_steps", "epochs", "batch_size", "lr",
                                                   "lr_min", "warmup", "augment", "seed")
              if key in train]
    for split, entry in data.items():
        if entry:
            cfg = entry["config"] or {}
            lines.append(f"- {split} data: `{entry['folder']}` ({cfg.get('eval_setup', '?')} "
                         f"fold {cfg.get('fold', '?')}, {len(cfg.get('tasks') or [])} tasks)")
    lines += ["", "## Results (AUCCESS)", "",
              "| setup | fold | split | tasks x candidates | ours | published (paper scale) |",
              "|---|---|---|---|---|---|"]
    for entry in evaluations:
        published = PUBLISHED[published_row].text(entry["eval_setup"]) if published_row else "–"
        lines.append(f"| {entry['eval_setup']} | {entry['fold']} | {entry['split']} | "
                     f"{entry['num_tasks']} x {entry['candidates']} | {entry['auccess']:.2f} | "
                     f"{published} |")
    if not evaluations:
        lines.append("| – | – | – | – | not evaluated | – |")
    lines += ["", "## Use", "", "```bash",
              "lfid evaluate --run PATH_OR_hf:OWNER/NAME --eval-setup ball_within_template --fold 0",
              "```", "", "## Rebuild", "", "```bash", command or _train_command(train), "```", ""]
    return "\n".join(lines)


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
    return " ".join(parts) + " --train-data DATA  # DATA: built from data_config.json"
