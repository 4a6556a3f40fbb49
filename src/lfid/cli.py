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


def _subset(fold_split, per_template: Optional[int]) -> Optional[tuple]:
    """The first ``per_template`` tasks of each template (a CPU-scale subset)."""
    from lfid.tasks import group_by_template

    if per_template is None:
        return None
    return tuple(t for ids in group_by_template(fold_split).values() for t in ids[:per_template])


def _make_scorer(args: argparse.Namespace, cache_dir: Path):
    from lfid.evaluate import RandomScorer

    if args.scorer == "random":
        return RandomScorer(seed=args.seed)
    raise LfidError(f"Unknown scorer {args.scorer!r}.")


def cmd_evaluate(args: argparse.Namespace) -> None:
    from lfid.evaluate import EvalConfig, evaluate, parse_shard, summary_table
    from lfid.sim.pool import SimulatorPool
    from lfid.tasks import get_fold

    cache_dir = args.cache_dir or default_cache_dir()
    with SimulatorPool(num_workers=args.workers, venv=args.sim_venv, cache_dir=cache_dir) as pool:
        split = get_fold(args.eval_setup, args.fold, cache_dir, pool).split(args.split)
        config = EvalConfig(eval_setup=args.eval_setup, fold=args.fold, split=args.split,
                            candidates=args.candidates,
                            tasks=_subset(split, args.tasks_per_template),
                            shard=parse_shard(args.shard))
        scorer = _make_scorer(args, cache_dir)
        index, count = config.shard
        out = args.out or (default_cache_dir().parent / "evaluations" /
                           f"{scorer.name}-{config.eval_setup}-{config.fold}-{config.candidates}"
                           + (f"-{len(config.tasks)}tasks" if config.tasks else "")
                           + (f"-shard{index}of{count}" if count > 1 else ""))
        results = evaluate(scorer, config, pool, cache_dir, out, progress=not args.quiet)
    print(summary_table(results))
    print(f"results: {Path(out) / 'results.json'}")


def cmd_merge(args: argparse.Namespace) -> None:
    from lfid.evaluate import RESULTS_NAME, merge_results, summary_table
    from lfid.files import write_json_atomic

    results = merge_results(args.shards)
    write_json_atomic(args.out / RESULTS_NAME, results, indent=1)
    print(summary_table(results))
    print(f"results: {args.out / RESULTS_NAME}")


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

    evaluate = commands.add_parser("evaluate", help="AUCCESS of a scorer with the official protocol")
    evaluate.add_argument("--scorer", default="random", choices=("random",),
                          help="random: PHYRE's RAND baseline")
    evaluate.add_argument("--eval-setup", default="ball_within_template",
                          choices=("ball_within_template", "ball_cross_template"))
    evaluate.add_argument("--fold", type=int, default=0, choices=range(10), metavar="0..9")
    evaluate.add_argument("--split", default="test", choices=("train", "dev", "test"))
    evaluate.add_argument("--candidates", type=_positive_int, default=10_000,
                          help="first K standard actions scored per task (default 10000)")
    evaluate.add_argument("--tasks-per-template", type=_positive_int, default=None,
                          help="evaluate only the first N tasks of each template (CPU scale)")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the random scorer")
    evaluate.add_argument("--shard", default=None,
                          help="i/N: evaluate every N-th task from i (default: RANK/WORLD_SIZE "
                               "under torchrun, else all)")
    evaluate.add_argument("--out", type=Path, default=None,
                          help="output folder (default: $LFID_HOME/evaluations/...)")
    evaluate.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_pool_args(evaluate)
    evaluate.set_defaults(run=cmd_evaluate)

    merge = commands.add_parser("merge", help="join sharded evaluations into one results.json")
    merge.add_argument("out", type=Path, help="folder for the merged results.json")
    merge.add_argument("shards", type=Path, nargs="+", help="the shards' results.json files")
    merge.set_defaults(run=cmd_merge)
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
