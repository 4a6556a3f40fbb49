"""Reading exported runs (``lfid export``): the files of an exported folder,
the check of its weights against their recorded hash, and ``hf:OWNER/NAME``
resolved through the local Hugging Face cache. It reads safetensors and
JSON only, and sits below the models (serial AD reads a predictor from an
exported folder), as ``lfid.checkpoints`` does for run folders.
"""

from __future__ import annotations

from pathlib import Path

from lfid.errors import LfidError
from lfid.files import read_json, sha256_file

FORMAT = 1
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
TRAINING = "training_config.json"
DATA = "data_config.json"
EVALUATIONS = "evaluations.json"
MANIFEST = "lfid_export.json"
CARD = "README.md"
HUB_PREFIX = "hf:"


def is_export(path: Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def resolve_run(spec) -> Path:
    """A run folder, checkpoint file or exported folder as given, or
    ``hf:OWNER/NAME[@REVISION]`` as its snapshot in the local Hugging Face
    cache (nothing is downloaded)."""
    text = str(spec)
    if not text.startswith(HUB_PREFIX):
        return Path(spec)
    repo, _, revision = text[len(HUB_PREFIX):].partition("@")
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    try:
        return Path(snapshot_download(repo, revision=revision or None, local_files_only=True))
    except (LocalEntryNotFoundError, OSError, ValueError):
        raise LfidError(f"{repo} is not in the local Hugging Face cache; download it first with "
                        f"`huggingface-cli download {repo}`.") from None


def export_weights(folder: Path) -> tuple:
    """(construction config, {name: tensor}) of an exported folder, read with
    safetensors and json only, after checking the weights' SHA-256."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    manifest = read_json(folder / MANIFEST) or {}
    if manifest.get("format") != FORMAT:
        raise LfidError(f"{folder} is an export of format {manifest.get('format')!r}; this lfid "
                        f"reads format {FORMAT}.")
    weights = folder / WEIGHTS
    if not weights.is_file() or sha256_file(weights) != manifest.get("weights_sha256"):
        raise LfidError(f"The weights in {folder} do not match the hash its {MANIFEST} records "
                        f"(changed or incomplete); download or export the run again.")
    config = {k: v for k, v in (read_json(folder / CONFIG) or {}).items() if k != "model_type"}
    try:
        return config, load_file(weights)
    except SafetensorError as error:
        raise LfidError(f"The weights in {folder} are not a safetensors file ({error}).") from None
