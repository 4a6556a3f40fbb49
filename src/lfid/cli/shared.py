"""What the commands share: the task selection, the simulator pool a
command asks for, and the readers of the flags that carry lists."""

from __future__ import annotations

from dataclasses import replace
from typing import Optional, Sequence

from lfid.errors import LfidError
from lfid.experiment.spec import SCALES
from lfid.train_config import VIDEO_CLASSIFIERS


def _open_pool(args):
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


def _select_tasks(args, pool) -> list:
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


def _scale(name: str, families: Optional[str]):
    """The named scale, with its family set replaced where --families gives one."""
    scale = SCALES[name]
    return scale if families is None else replace(scale, families=families)


def _model_options(args) -> dict:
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
