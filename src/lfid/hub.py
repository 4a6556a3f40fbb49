"""Reading exported runs (``lfid export``): the files of an exported folder,
checked against the hashes its manifest records, and ``hf:OWNER/NAME``
resolved through the local Hugging Face cache. It reads safetensors and
JSON only, and sits below the models (serial AD reads a predictor from an
exported folder), as ``lfid.checkpoints`` does for run folders.

An exported folder may come from a stranger, so it is data, never
instructions: every file lfid reads from it is listed in the manifest with
its SHA-256 and refused when it differs; its model config is checked against
the family's schema before anything is built (``lfid.models.registry``).
The model card (README.md) is not listed: lfid never reads it, and a Hub
owner may edit it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

from lfid.errors import LfidError
from lfid.files import sha256_file

FORMAT = 2  # 2: every file hashed (1 hashed the weights alone)
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
TRAINING = "training_config.json"
DATA = "data_config.json"
EVALUATIONS = "evaluations.json"
MANIFEST = "lfid_export.json"
CARD = "README.md"
HASHED = (WEIGHTS, CONFIG, TRAINING, DATA, EVALUATIONS)
HUB_PREFIX = "hf:"


def is_export(path: Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def hub_spec(spec) -> Optional[tuple]:
    """(repo, revision or None) of ``hf:OWNER/NAME[@REVISION]``; None for a path."""
    text = str(spec)
    if not text.startswith(HUB_PREFIX):
        return None
    repo, _, revision = text[len(HUB_PREFIX):].partition("@")
    return repo, revision or None


def download_command(repo: str) -> str:
    """The huggingface_hub command (its ``hf`` CLI) that fetches ``repo``."""
    return f"hf download {repo}"


def upload_command(repo: str, folder) -> str:
    """The huggingface_hub command (its ``hf`` CLI) that publishes ``folder`` as ``repo``."""
    return f"hf upload {repo} {folder}"


def resolve_run(spec) -> Path:
    """A run folder, checkpoint file or exported folder as given, or
    ``hf:OWNER/NAME[@REVISION]`` as its snapshot in the local Hugging Face
    cache (nothing is downloaded)."""
    hub = hub_spec(spec)
    if hub is None:
        return Path(spec)
    repo, revision = hub
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    try:
        return Path(snapshot_download(repo, revision=revision, local_files_only=True))
    except (LocalEntryNotFoundError, OSError, ValueError):
        raise LfidError(f"{repo} is not in the local Hugging Face cache; download it first with "
                        f"`{download_command(repo)}`.") from None


def read_manifest(folder: Path) -> dict:
    """The manifest of an exported folder, checked: this format, and a hash
    for every file lfid reads."""
    folder = Path(folder)
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        raise LfidError(f"{folder / MANIFEST} is not readable JSON; download or export the run "
                        f"again.") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise LfidError(f"{folder} is an export of format {found!r:.20}; this lfid reads format "
                        f"{FORMAT} (export the run again with this lfid).")
    files = manifest.get("files")
    if not isinstance(files, dict) or set(files) != set(HASHED) or not all(
            isinstance(v, str) for v in files.values()):
        raise LfidError(f"{folder / MANIFEST} does not hash every file of the export "
                        f"({', '.join(HASHED)}); download or export the run again.")
    return manifest


def verify_export(folder: Path) -> None:
    """Check every file the manifest of an exported folder lists against its
    SHA-256 (once: a reader then parses them with ``export_json``)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    for name in HASHED:
        path = folder / name
        if not path.is_file() or sha256_file(path) != manifest["files"][name]:
            raise LfidError(f"{name} in {folder} does not match the hash its {MANIFEST} records "
                            f"(changed, missing or incomplete); download or export the run "
                            f"again.")


def export_json(folder: Path, name: str):
    """The JSON of a file of an exported folder already checked by ``verify_export``."""
    path = Path(folder) / name
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        raise LfidError(f"{path} is not JSON; download or export the run again.") from None


def export_weights(folder: Path) -> tuple:
    """(construction config, {name: tensor}) of an exported folder, read with
    safetensors and json only, after checking every file's SHA-256. The
    config is as stored: ``lfid.models.rebuild`` checks it before building."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    verify_export(folder)
    stored = export_json(folder, CONFIG)
    if not isinstance(stored, dict):
        raise LfidError(f"{folder / CONFIG} holds no mapping of model options; download or "
                        f"export the run again.")
    config = {k: v for k, v in stored.items() if k != "model_type"}
    try:
        return config, load_file(folder / WEIGHTS)
    except (SafetensorError, OSError, ValueError) as error:
        raise LfidError(f"The weights in {folder} are not a safetensors file "
                        f"({str(error)[:120]}).") from None
