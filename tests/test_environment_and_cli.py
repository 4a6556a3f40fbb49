"""Simulator-venv discovery and setup, and the command line's error handling."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from lfid.sim.environment import SimEnvironmentError, find_python39
from lfid.sim.setup import setup_sim_env

LFID = [sys.executable, "-m", "lfid.cli"]


def test_explicit_interpreter_that_is_not_39_is_refused(monkeypatch):
    monkeypatch.setenv("LFID_SIM_PYTHON", sys.executable)
    with pytest.raises(SimEnvironmentError, match="is not a working Python 3.9"):
        find_python39()


def test_no_interpreter_anywhere_says_how_to_get_one(monkeypatch, tmp_path):
    monkeypatch.delenv("LFID_SIM_PYTHON", raising=False)
    monkeypatch.delenv("PYENV_ROOT", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))
    with pytest.raises(SimEnvironmentError) as error:
        find_python39()
    assert "uv python install 3.9" in str(error.value)


def test_setup_is_idempotent(sim_venv):
    lines = []
    record = setup_sim_env(sim_venv, log=lines.append)
    assert record["phyre"] == "0.2.2" and record["python"].startswith("3.9.")
    assert record["verified_status"] in (-1, 1)
    assert lines and lines[0].startswith("simulator environment ok")


def test_cli_error_is_one_sentence_without_traceback(tmp_path):
    env = dict(os.environ, LFID_SIM_VENV=str(tmp_path / "missing"), LFID_HOME=str(tmp_path))
    done = subprocess.run(LFID + ["showcase"], capture_output=True, text=True, env=env)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert done.stderr.count("\n") == 1 and "run `lfid setup`" in done.stderr


def test_cli_rejects_bad_arguments():
    done = subprocess.run(LFID + ["showcase", "--fold", "12"], capture_output=True, text=True)
    assert done.returncode == 2 and "invalid choice" in done.stderr


def test_showcase_prints_real_results():
    done = subprocess.run(LFID + ["showcase", "--tasks-per-template", "1", "--actions", "20"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "PHYRE 0.2.2" in done.stdout and "00024" in done.stdout
    assert "500 simulations" in done.stdout
