"""Small file helpers shared by every stage: a reader never sees a half-written file."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Optional


def write_json_atomic(path: Path, payload, indent: Optional[int] = None) -> None:
    """Write JSON to a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as stream:
            json.dump(payload, stream, indent=indent)
            stream.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_json(path: Path) -> Optional[dict]:
    """The JSON in ``path``, or None where it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def gib(size: float) -> str:
    return f"{size / 2 ** 30:.2f} GiB"


def check_free_space(folder: Path, needed: int, what: str) -> None:
    """Stop before a build that will not fit: one sentence with the bytes
    needed, the bytes free and the folder."""
    from lfid.errors import LfidError

    folder = Path(folder)
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if needed > free:
        raise LfidError(f"{what} needs {gib(needed)} ({needed:,} bytes) in {folder} but only "
                        f"{gib(free)} ({free:,} bytes) are free there; free space or choose "
                        f"another folder.")


def stored_path(record_path: Path, stored: str) -> Path:
    """A path a record holds (an evaluation folder, a heat map): absolute in
    a live record, relative to the record's folder in an archive (``lfid
    archive``); joining handles both, since an absolute path replaces the base."""
    return Path(record_path).parent / stored


def read_yaml(path: Path, max_bytes: int, what: str):
    """The data of a small YAML file (``what``: "options file", ...), or one
    sentence: the file is missing, larger than ``max_bytes``, not text, not YAML.
    The size is checked before anything is read."""
    import yaml

    from lfid.errors import LfidError

    path = Path(path)
    if not path.is_file():
        raise LfidError(f"The {what} {path} does not exist.")
    if path.stat().st_size > max_bytes:
        raise LfidError(f"{path} is larger than an {what} ({max_bytes:,} bytes).")
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise LfidError(f"{path} is not valid YAML ({first}).") from None
