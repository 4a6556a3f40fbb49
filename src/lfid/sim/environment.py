"""The simulator environment: a Python 3.9 venv holding phyre 0.2.2.

PHYRE 0.2.2 ships wheels for CPython <= 3.9 only, so it cannot live in the main
(3.11) environment. This module finds a 3.9 interpreter and knows the venv's
layout and record (``<venv>/lfid-sim.json``); ``lfid.sim.setup`` makes the
venv and verifies it through a real worker, above the pool that needs it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Optional

from lfid.errors import LfidError
from lfid.files import read_json

SIM_PYTHON_VERSION = (3, 9)
SIM_REQUIREMENTS = ("phyre==0.2.2", "numpy<1.24")
RECORD_NAME = "lfid-sim.json"
HOW_TO_GET_PYTHON39 = (
    "install one with `uv python install 3.9` or `pyenv install 3.9`, "
    "or point $LFID_SIM_PYTHON at a Python 3.9 executable"
)


class SimEnvironmentError(LfidError):
    """The simulator environment is missing or broken."""


def _python_version(executable: str) -> Optional[tuple[int, int]]:
    """(major, minor) of an interpreter, or None where it does not run
    (a pyenv shim for a version that is not active exits non-zero)."""
    try:
        out = subprocess.run(
            [executable, "-c", "import sys; print('%d %d' % sys.version_info[:2])"],
            capture_output=True, text=True, timeout=30, check=True)
        major, minor = out.stdout.split()
        return int(major), int(minor)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None


def _pyenv_candidates() -> list[str]:
    pyenv = shutil.which("pyenv")
    roots = []
    if pyenv:
        try:
            roots.append(subprocess.run([pyenv, "root"], capture_output=True, text=True,
                                        timeout=30, check=True).stdout.strip())
        except (OSError, subprocess.SubprocessError):
            pass
    if os.environ.get("PYENV_ROOT"):
        roots.append(os.environ["PYENV_ROOT"])
    roots.append(str(Path.home() / ".pyenv"))
    found = []
    for root in dict.fromkeys(roots):
        versions = Path(root) / "versions"
        if versions.is_dir():
            # Newest 3.9.x first.
            for version in sorted(versions.glob("3.9*"), key=lambda p: p.name, reverse=True):
                found.append(str(version / "bin" / "python3.9"))
    return found


def _uv_candidate() -> list[str]:
    uv = shutil.which("uv")
    if not uv:
        return []
    try:
        out = subprocess.run([uv, "python", "find", "3.9"], capture_output=True, text=True,
                             timeout=60, check=True)
        return [out.stdout.strip()] if out.stdout.strip() else []
    except (OSError, subprocess.SubprocessError):
        return []


def find_python39() -> str:
    """A working Python 3.9 interpreter: ``$LFID_SIM_PYTHON``, then ``python3.9``
    on PATH, then pyenv's versions, then ``uv python find 3.9``."""
    explicit = os.environ.get("LFID_SIM_PYTHON")
    if explicit:
        if _python_version(explicit) != SIM_PYTHON_VERSION:
            raise SimEnvironmentError(
                f"$LFID_SIM_PYTHON={explicit} is not a working Python 3.9; "
                f"point it at one or unset it, or {HOW_TO_GET_PYTHON39}.")
        return explicit
    candidates = [c for c in [shutil.which("python3.9")] if c]
    candidates += _pyenv_candidates()
    for candidate in candidates:
        if _python_version(candidate) == SIM_PYTHON_VERSION:
            return candidate
    for candidate in _uv_candidate():  # last: `uv python find` may be slow
        if _python_version(candidate) == SIM_PYTHON_VERSION:
            return candidate
    raise SimEnvironmentError(
        f"No Python 3.9 interpreter found (PHYRE 0.2.2 needs one); {HOW_TO_GET_PYTHON39}.")


def venv_python(venv: Path) -> Path:
    return Path(venv) / "bin" / "python"


def load_record(venv: Path) -> Optional[dict]:
    """The record ``setup_sim_env`` wrote, or None where there is none."""
    return read_json(Path(venv) / RECORD_NAME)


def require_sim_python(venv: Path) -> Path:
    """The simulator venv's interpreter; a clear error where setup has not run."""
    python = venv_python(venv)
    if not python.exists() or load_record(venv) is None:
        raise SimEnvironmentError(
            f"The simulator environment at {venv} is missing or incomplete; "
            f"run `lfid setup` (or `make setup`) to create it.")
    return python


def run_step(command: list[str], what: str) -> None:
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        tail = (result.stderr or result.stdout).strip().splitlines()[-5:]
        raise SimEnvironmentError(
            f"Could not {what} ({' '.join(command[:3])} ... exited {result.returncode}): "
            + " | ".join(tail))
