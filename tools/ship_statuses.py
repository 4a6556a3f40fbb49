"""Write lfid's shipped statuses (``lfid.data.shipped``) from a status cache.

    python tools/ship_statuses.py [--cache ROOT] [--verify N] [--out FILE]

It takes the cpu scale's train + dev tasks of ``SHIPPED_SELECTIONS`` from the
1,000-action status cache at ROOT (default $LFID_HOME/cache/status), simulating
the ones it lacks, checks N random statuses of them on the simulator again,
writes FILE (default src/lfid/data/shipped_statuses_ball_1000.npz) and prints the SHA-256 to
pin as ``SHIPPED_SHA256``. The cache's statuses must have been simulated
(`lfid cache build --no-shipped`), not copied from an earlier file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lfid.data.cache import StatusCache, build_status_cache, verify_statuses
from lfid.data.shipped import SHIPPED_FILE, SHIPPED_SELECTIONS, write_shipped
from lfid.errors import LfidError, run_script
from lfid.experiment.spec import SCALES, fold_tasks
from lfid.files import read_json
from lfid.paths import default_cache_dir
from lfid.sim.pool import SimulatorPool

ACTIONS = 1000


def shipped_tasks() -> list:
    """The sorted union of the cpu scale's train + dev tasks of the selections."""
    tasks: set = set()
    for eval_setup, fold in SHIPPED_SELECTIONS:
        tasks |= set(fold_tasks(SCALES["cpu"], eval_setup, fold, "test")[0])
    return sorted(tasks)


def simulated_tasks(cache: StatusCache) -> set:
    """The tasks that a build record of ``cache`` says it simulated."""
    done: set = set()
    for path in sorted((cache.folder / "builds").glob("*.json")):
        done |= set((read_json(path) or {}).get("simulated", []))
    return done


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--verify", type=int, default=5000)
    parser.add_argument("--out", type=Path, default=SHIPPED_FILE)
    args = parser.parse_args(argv)
    tasks = shipped_tasks()
    with SimulatorPool() as pool:
        phyre = pool.versions()["phyre"]
        cache = StatusCache(args.cache or default_cache_dir() / "status", ACTIONS, create=True,
                            phyre_version=phyre)
        simulated = simulated_tasks(cache)
        copied = [t for t in tasks if cache.has(t) and t not in simulated]
        if copied:
            raise LfidError(f"{len(copied)} of the tasks in {cache.folder} (first: {copied[0]}) "
                            f"were copied there, not simulated; give --cache an empty folder.")
        build_status_cache(cache, tasks, pool, use_official=False, use_shipped=False)
        statuses = cache.matrix(tasks)
        verify_statuses(pool, tasks, cache.actions(), statuses, args.verify,
                        f"the cache {cache.folder}",
                        "build it again with `lfid cache build --no-shipped`")
    sha = write_shipped(args.out, tasks, statuses, phyre)
    print(f"{len(tasks)} tasks x {ACTIONS} actions, {args.verify} statuses verified: "
          f"{args.out} ({args.out.stat().st_size:,} bytes)\nSHIPPED_SHA256 = \"{sha}\"")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
