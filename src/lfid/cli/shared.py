"""What the commands share: the types of their flags, the task selectors,
the simulator pool a command asks for, and the parser that answers a bad
flag in one line."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

from lfid.errors import LfidError
from lfid.experiment.spec import FAMILY_SETS, SCALES
from lfid.tasks import EVAL_SETUPS
from lfid.train_config import VIDEO_CLASSIFIERS


SCALE_NAMES = tuple(SCALES)
# The config fields each command takes as flags (lfid.cli_flags).
TRAIN_FLAGS = ("dev_data", "test_data", "input", "num_frames", "epochs", "max_steps",
               "batch_size", "lr", "lr_min", "warmup", "weight_decay", "grad_clip", "ema",
               "micro_batch", "grad_checkpointing", "balanced", "balanced_draws", "augment",
               "precision", "compile", "channels_last", "seed", "init_seed", "data_seed",
               "log_every", "checkpoint_every", "tensorboard")
DATA_FLAGS = ("num_actions", "positives", "negatives", "near_solved", "near_sigma",
              "resolution", "frames", "seed")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _grad_clip(text: str):
    """--grad-clip: a positive float, or 'none' for no clipping."""
    if text.lower() == "none":
        return "none"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number or none, got {text!r}")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number or none, got {text!r}")
    return value


def _add_pool_args(parser: argparse.ArgumentParser, ray: bool = False) -> None:
    parser.add_argument("--workers", type=_positive_int, default=None,
                        help="simulator worker processes (default: all cores; with --ray: Ray "
                             "actors, default every CPU of the cluster)")
    if ray:
        parser.add_argument("--ray", nargs="?", const="auto", default=None, metavar="ADDRESS",
                            help="simulate on a Ray cluster: ADDRESS, or $RAY_ADDRESS, or a Ray "
                                 "of this machine (needs pip install 'lfid[ray]')")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="where status caches live (status/ in it) unless a command names "
                             "its own; the lfid home is its parent (default: $LFID_HOME/cache)")
    parser.add_argument("--sim-venv", type=Path, default=None,
                        help="the simulator venv (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)")


def _open_pool(args: argparse.Namespace):
    """The simulator backend a command asked for: the local pool, or Ray's with --ray."""
    if getattr(args, "ray", None) is not None:
        from lfid.sim.ray_pool import RaySimulatorPool

        address = None if args.ray == "auto" else args.ray
        return RaySimulatorPool(address=address, num_actors=args.workers, venv=args.sim_venv)
    from lfid.sim.pool import SimulatorPool

    return SimulatorPool(num_workers=args.workers, venv=args.sim_venv)


def _subset(fold_split, per_template: Optional[int]) -> Optional[tuple]:
    """The first ``per_template`` tasks of each template (a CPU-scale subset)."""
    from lfid.tasks import first_per_template

    return None if per_template is None else first_per_template(fold_split, per_template)


def _add_task_args(parser: argparse.ArgumentParser, default_split: str,
                   every_task: bool = False,
                   splits: tuple = ("train", "dev", "test", "train+dev")) -> None:
    """The task selectors every command shares. every_task: offer ``--split
    all`` (all 2500 tasks), for commands that are not tied to one fold's split."""
    splits = splits + (("all",) if every_task else ())
    parser.add_argument("--eval-setup", default="ball_within_template", choices=EVAL_SETUPS,
                        help="the eval setup whose fold is used (default ball_within_template)")
    parser.add_argument("--fold", type=int, default=0, choices=range(10), metavar="0..9",
                        help="the fold of the eval setup (default 0)")
    parser.add_argument("--split", default=default_split, choices=splits,
                        help=f"which tasks of the fold (default {default_split}"
                             + ("; all: every one of the eval setup's tier, 2500 tasks)" if every_task else ")"))
    parser.add_argument("--templates", default=None,
                        help="comma-separated templates to keep, e.g. 00000,00013")
    parser.add_argument("--task-ids", default=None,
                        help="comma-separated task ids (instead of a fold's split)")
    parser.add_argument("--tasks-per-template", type=_positive_int, default=None,
                        help="keep only the first N tasks of each template (CPU scale)")


def _select_tasks(args: argparse.Namespace, pool) -> list:
    from lfid.tasks import get_fold, task_ids_of, tier_of_setup, tier_of_tasks

    if args.task_ids:
        tasks = sorted(set(args.task_ids.split(",")))
        pool.templates(tasks)  # validates the ids
        tier_of_tasks(tasks)  # one tier: one action list
    elif args.split == "all":
        tasks = list(task_ids_of(tier_of_setup(args.eval_setup)))
    else:
        tasks = list(get_fold(args.eval_setup, args.fold).split(args.split))
    if args.templates:
        keep = set(args.templates.split(","))
        tasks = [t for t in tasks if t.split(":")[0] in keep]
    subset = _subset(tasks, args.tasks_per_template)
    tasks = list(subset) if subset is not None else tasks
    if not tasks:
        raise LfidError("The task selection is empty; check --split, --templates and --task-ids.")
    return tasks


def _csv(text: Optional[str]) -> Optional[tuple]:
    return tuple(part.strip() for part in text.split(",") if part.strip()) if text else None


def _family_sources(items: Optional[Sequence[str]]) -> dict:
    """['vit=hub', 'timesformer=/w/k600'] -> {'vit': 'hub', 'timesformer': '/w/k600'}."""
    sources = {}
    for item in items or ():
        family, sep, source = item.partition("=")
        if not sep or not family or not source:
            raise LfidError(f"--pretrained takes FAMILY=SOURCE (for example vit=hub or "
                            f"timesformer=/weights/k600), got {item!r}.")
        sources[family.strip()] = None if source.strip() == "none" else source.strip()
    return sources


def _add_families_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--families", choices=tuple(FAMILY_SETS),
                        help="the model families trained for the ViT and TimeSformer cells: cnn "
                             "(the pixel ResNet and the video CNN) or transformers (the models "
                             "as named); default the scale's (cpu: " + SCALES["cpu"].families
                             + ", paper: " + SCALES["paper"].families + "); the record goes to "
                             "<name>-<preset>-<families> where models are replaced")


def _scale(name: str, families: Optional[str]):
    """The named scale, with its family set replaced where --families gives one."""
    scale = SCALES[name]
    return scale if families is None else replace(scale, families=families)


def _model_options(args: argparse.Namespace) -> dict:
    """Model options the CLI passes through: frames for video classifiers, AD's
    schedule and classifier."""
    options = {}
    if args.model in VIDEO_CLASSIFIERS:
        options["num_frames"] = args.num_frames or 1
    if args.model == "ad":
        options.update(freeze_predictor=args.freeze_predictor, alpha=args.alpha, beta=args.beta)
        if args.classifier is not None:
            options["classifier"] = args.classifier
    elif args.freeze_predictor:
        raise LfidError("--freeze-predictor is an option of --model ad (the serial schedule).")
    elif args.classifier is not None:
        raise LfidError("--classifier is an option of --model ad (its video classifier).")
    return options


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad flag answered in one line (the problem and where
    to look), not the usage block; subcommands' parsers are of this class too."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


