"""What a simulator pool's start costs, with and without phyre's tasks split
by template (``lfid.sim.task_dumps``), side by side in one run.

Each trial starts a fresh ``SimulatorPool`` and asks it for the status of one
action on each of ``--workers`` ball tasks, so every worker loads a task, as
at the start of every ``lfid`` command:
- cold: the split is removed first, so each worker deserialises phyre's ball
  dump (7,137 tasks) and writes the split again, the cost of the first pool
  after ``lfid setup``;
- warm: each worker reads one template's 100 tasks from the split.
The split is a derived cache in the simulator venv; this script deletes and
rebuilds it. For scale, it also times phyre's own ``load_compiled_task_dict()``
of both dumps, which is what every worker did before the split.

Usage: python benchmarks/bench_pool_start.py [--trials 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np

from lfid.errors import run_script
from lfid.paths import default_sim_venv
from lfid.sim.environment import venv_python
from lfid.sim.pool import SimulatorPool
from lfid.sim.task_dumps import split_root

TASKS = ["00000:000", "00001:000", "00002:000", "00003:000"]
WHOLE_DUMP = ("import time, phyre; t = time.perf_counter(); "
              "phyre.loader.load_compiled_task_dict(); print(time.perf_counter() - t)")


def pool_start_s(workers: int) -> float:
    started = time.perf_counter()
    with SimulatorPool(workers) as pool:
        pool.statuses(TASKS[:workers], np.full((workers, 3), 0.5))
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2, choices=range(1, len(TASKS) + 1))
    args = parser.parse_args()
    venv = default_sim_venv()
    cold, warm = [], []
    for _ in range(args.trials):
        shutil.rmtree(split_root(venv), ignore_errors=True)
        cold.append(pool_start_s(args.workers))
        warm.append(pool_start_s(args.workers))
    whole = [float(subprocess.run([str(venv_python(venv)), "-c", WHOLE_DUMP], check=True,
                                  capture_output=True, text=True).stdout)
             for _ in range(args.trials)]
    print(f"pool of {args.workers} workers, start to the first statuses and close, "
          f"median of {args.trials} trials:")
    print(f"  cold (no split: each worker loads the ball dump, writes the split)  "
          f"{statistics.median(cold):6.2f} s")
    print(f"  warm (each worker reads one template from the split)                "
          f"{statistics.median(warm):6.2f} s")
    print(f"phyre's load_compiled_task_dict() of both dumps, in one process     "
          f"{statistics.median(whole):6.2f} s")


if __name__ == "__main__":
    sys.exit(run_script(main))
