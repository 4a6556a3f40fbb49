"""One training run as a job for a scheduler (a Ray task of ``lfid
experiment --ray``, a Slurm job of ``--slurm``): the same ``train`` as
everywhere, in-process on one device, or under torchrun on this node's GPUs
for DDP.

``python -m lfid.train_job CONFIG.json RUN_DIR`` is the entry torchrun starts.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Optional

from lfid.errors import LfidError


def train_job(config: dict, run_dir: str, processes: int = 1) -> dict:
    """Train ``config`` (TrainConfig fields) into ``run_dir``; returns the
    summary. processes > 1: DDP over that many local processes (torchrun),
    which this job claims the run folder for (``lfid.locks``) and starts in
    a session of its own, so that nothing of it outlives the job."""
    from lfid.locks import claim
    from lfid.train import TrainConfig, finished_summary, train

    if processes <= 1:
        return train(TrainConfig(**config), Path(run_dir), progress=False)
    run = Path(run_dir)
    wanted = TrainConfig(**config)
    with claim(run, f"the training of {run.name}",
               lambda: finished_summary(run, wanted) is not None) as mine:
        if not mine:
            return finished_summary(run, wanted)
        run.mkdir(parents=True, exist_ok=True)
        request = run / "job-config.json"
        request.write_text(json.dumps(config))
        command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                   "--nproc_per_node", str(processes), "-m", "lfid.train_job", str(request),
                   str(run)]
        done = run_process_group(command)
        if done.returncode != 0:
            raise LfidError(f"DDP training of {run} failed: {done.stderr.strip()[-500:]}")
        return json.loads((run / "summary.json").read_text())


def run_process_group(command: list, timeout: Optional[float] = None) -> subprocess.CompletedProcess:
    """Run ``command`` in a new session and wait for it; whatever ends the
    wait (a timeout, Ctrl-C, the job cancelled) ends its whole process tree,
    torchrun's ranks included, not torchrun alone."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=dict(os.environ), start_new_session=True)
    try:
        out, err = process.communicate(timeout=timeout)
    except BaseException:
        kill_process_tree(process)
        raise
    return subprocess.CompletedProcess(command, process.returncode, out, err)


def _descendants(pid: int) -> list:
    """Every live process below ``pid`` (children, their children, ...),
    read from /proc: torchrun starts each rank in a session of its own, so
    the ranks are not in torchrun's process group."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        children = [child for child, parent in parents.items() if parent in frontier]
        found += children
        frontier = children
    return found


def kill_process_tree(process: subprocess.Popen) -> None:
    """SIGKILL ``process`` (started with ``start_new_session``), its process
    group and every process below it, then reap it."""
    below = _descendants(process.pid)
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    for pid in below:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    process.wait()
