"""Provenance stored in every artifact: lfid's version and the git commit."""

from __future__ import annotations

import subprocess
from pathlib import Path

import lfid


def code_version() -> dict:
    """lfid's version and, in a git checkout, the commit."""
    version = {"lfid": lfid.__version__}
    try:
        root = Path(__file__).resolve().parents[2]
        version["git"] = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                                        capture_output=True, text=True, timeout=10,
                                        check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        version["git"] = None
    return version
