"""benchmarks/gpu_check.py, the script for the day a GPU is lent, must not
rot: its smoke mode runs every measurement with tiny shapes on this machine."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.py"


def test_gpu_check_smoke_measures_every_figure(tmp_path):
    out = tmp_path / "figures.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--smoke", "--steps", "1", "--json",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert set(figures) >= {"vit_train", "vit_infer", "timesformer_train_checkpointed",
                            "timesformer_train_plain", "timesformer_infer"}
    assert "training, batch 8" in done.stdout and "clips/s" in done.stdout


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_gpu_check_without_a_gpu_says_so():
    done = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and "no CUDA device here" in done.stderr
