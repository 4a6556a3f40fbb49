"""Default locations on disk. Only the command line and constructors' defaults
use these; every stage takes its paths explicitly."""

from __future__ import annotations

import os
from pathlib import Path


def lfid_home() -> Path:
    """Root of everything lfid writes by default: ``$LFID_HOME`` or ``~/.cache/lfid``."""
    return Path(os.environ.get("LFID_HOME") or Path.home() / ".cache" / "lfid").expanduser()


def default_sim_venv() -> Path:
    """The simulator venv: ``$LFID_SIM_VENV`` or ``<lfid home>/sim-venv``."""
    explicit = os.environ.get("LFID_SIM_VENV")
    return Path(explicit).expanduser() if explicit else lfid_home() / "sim-venv"


def default_cache_dir() -> Path:
    """Cached derived data (fold lists, action lists, status caches)."""
    return lfid_home() / "cache"
