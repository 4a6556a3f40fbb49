"""The ``lfid`` command line: one console script, one subcommand per stage.

Arguments are validated here, at the boundary; an LfidError is printed as one
sentence (no traceback) and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.paths import default_cache_dir, default_sim_venv


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _add_pool_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=_positive_int, default=None,
                        help="simulator worker processes (default: all cores)")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="cached folds and task lists (default: $LFID_HOME/cache)")
    parser.add_argument("--sim-venv", type=Path, default=None,
                        help="the simulator venv (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)")


def cmd_setup(args: argparse.Namespace) -> None:
    from lfid.sim.environment import setup_sim_env

    setup_sim_env(args.venv or default_sim_venv(), force=args.force)


def cmd_showcase(args: argparse.Namespace) -> None:
    """Real PHYRE results through the pool: the first standard actions on a few
    test tasks of each template, and how often they solve them."""
    from lfid.sim.pool import SimulatorPool
    from lfid.tasks import get_fold, group_by_template, standard_actions

    cache_dir = args.cache_dir or default_cache_dir()
    with SimulatorPool(num_workers=args.workers, venv=args.sim_venv, cache_dir=cache_dir) as pool:
        fold = get_fold(args.eval_setup, args.fold, cache_dir, pool)
        by_template = group_by_template(fold.test)
        tasks = [t for ids in by_template.values() for t in ids[:args.tasks_per_template]]
        actions = standard_actions(args.actions)
        pair_tasks = [t for t in tasks for _ in range(len(actions))]
        pair_actions = np.tile(actions, (len(tasks), 1))
        started = time.perf_counter()
        statuses = pool.statuses(pair_tasks, pair_actions)
        seconds = time.perf_counter() - started
        versions = pool.versions()
    statuses = statuses.reshape(len(tasks), len(actions))
    print(f"PHYRE {versions['phyre']} (Python {versions['python']}), {args.eval_setup} fold "
          f"{args.fold} test tasks, first {len(actions)} standard actions each")
    print(f"{'template':>8} {'tasks':>5} {'valid %':>8} {'solved % of valid':>18}")
    for template in by_template:
        rows = [i for i, t in enumerate(tasks) if t.startswith(template)]
        block = statuses[rows]
        valid = (block != 0).sum()
        print(f"{template:>8} {len(rows):>5} {100 * valid / block.size:8.1f} "
              f"{100 * (block == 1).sum() / max(valid, 1):18.2f}")
    print(f"{statuses.size} simulations in {seconds:.1f} s "
          f"({statuses.size / seconds:.0f}/s on {pool.num_workers} workers)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lfid", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    setup = commands.add_parser("setup", help="create and verify the Python 3.9 simulator venv")
    setup.add_argument("--venv", type=Path, default=None,
                       help="where to create it (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)")
    setup.add_argument("--force", action="store_true", help="rebuild even if it looks fine")
    setup.set_defaults(run=cmd_setup)

    showcase = commands.add_parser("showcase", help="simulate standard actions on a few tasks")
    showcase.add_argument("--eval-setup", default="ball_within_template",
                          choices=("ball_within_template", "ball_cross_template"))
    showcase.add_argument("--fold", type=int, default=0, choices=range(10), metavar="0..9")
    showcase.add_argument("--tasks-per-template", type=_positive_int, default=2)
    showcase.add_argument("--actions", type=_positive_int, default=200)
    _add_pool_args(showcase)
    showcase.set_defaults(run=cmd_showcase)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.run(args)
    except LfidError as error:
        print(f"lfid: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lfid: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
