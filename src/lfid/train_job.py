"""One training run as a job for a scheduler (a Ray task of ``lfid
experiment --ray``): the same ``train`` as everywhere, in-process on one
device, or under torchrun on this node's GPUs for DDP.

``python -m lfid.train_job CONFIG.json RUN_DIR`` is the entry torchrun starts.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from lfid.errors import LfidError


def train_job(config: dict, run_dir: str, processes: int = 1) -> dict:
    """Train ``config`` (TrainConfig fields) into ``run_dir``; returns the
    summary. processes > 1: DDP over that many local processes (torchrun)."""
    from lfid.train import TrainConfig, train

    if processes <= 1:
        return train(TrainConfig(**config), Path(run_dir), progress=False)
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    request = run / "job-config.json"
    request.write_text(json.dumps(config))
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc_per_node", str(processes), "-m", "lfid.train_job", str(request), str(run)]
    done = subprocess.run(command, capture_output=True, text=True, env=dict(os.environ))
    if done.returncode != 0:
        raise LfidError(f"DDP training of {run} failed: {done.stderr.strip()[-500:]}")
    return json.loads((run / "summary.json").read_text())


def main() -> None:
    from lfid.train import TrainConfig, train

    config_path, run_dir = sys.argv[1:3]
    train(TrainConfig(**json.loads(Path(config_path).read_text())), Path(run_dir), progress=False)


if __name__ == "__main__":
    main()
