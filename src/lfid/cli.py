"""The ``lfid`` command line: one console script, one subcommand per stage.

Arguments are validated here, at the boundary; an LfidError is printed as one
sentence (no traceback) and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.cli_flags import config_flags, config_values, field_docs, renamed
from lfid.data.build import PRESETS as DATA_PRESETS, DataConfig
from lfid.errors import LfidError
from lfid.evaluate import EvalConfig
from lfid.experiment.spec import FAMILY_SETS, SCALES
from lfid.paths import default_cache_dir, default_sim_venv
from lfid.tasks import EVAL_SETUPS
from lfid.train_config import (INPUTS, MODEL_SIZES, PRECISIONS, TRAIN_PRESETS, VIDEO_CLASSIFIERS,
                               TrainConfig)

SCALE_NAMES = tuple(SCALES)
# The config fields each command takes as flags (lfid.cli_flags).
TRAIN_FLAGS = ("dev_data", "test_data", "input", "num_frames", "epochs", "max_steps",
               "batch_size", "lr", "lr_min", "warmup", "weight_decay", "grad_clip", "ema",
               "micro_batch", "grad_checkpointing", "balanced", "balanced_draws", "augment", "precision",
               "compile", "seed", "init_seed", "data_seed", "log_every", "checkpoint_every",
               "tensorboard")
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


def cmd_setup(args: argparse.Namespace) -> None:
    from lfid.sim.setup import setup_sim_env

    setup_sim_env(args.venv or default_sim_venv(), force=args.force)


def cmd_showcase(args: argparse.Namespace) -> None:
    """Real PHYRE results through the pool: the first standard actions on a few
    test tasks of each template, and how often they solve them."""
    from lfid.tasks import get_fold, group_by_template, standard_actions, tier_of_setup

    with _open_pool(args) as pool:
        fold = get_fold(args.eval_setup, args.fold)
        by_template = group_by_template(fold.test)
        tasks = [t for ids in by_template.values() for t in ids[:args.tasks_per_template]]
        actions = standard_actions(args.actions, tier=tier_of_setup(args.eval_setup))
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


def cmd_cache_build(args: argparse.Namespace) -> None:
    from lfid.data.cache import StatusCache, build_status_cache, describe_cache
    from lfid.evaluate import parse_shard
    from lfid.tasks import tier_of_tasks

    cache_dir = args.cache_dir or default_cache_dir()
    root = args.out or cache_dir / "status"
    shard = parse_shard(args.shard)
    with _open_pool(args) as pool:
        tasks = _select_tasks(args, pool)
        cache = StatusCache(root, args.actions, create=True,
                            phyre_version=pool.versions()["phyre"], tier=tier_of_tasks(tasks))
        record = build_status_cache(cache, tasks, pool, shard=shard,
                                    use_official=not args.no_official, progress=not args.quiet)
    print(f"{len(record['built'])} tasks built ({record['source']}), "
          f"{len(record['tasks']) - len(record['built'])} already there, {record['seconds']} s"
          + (f", {record['simulations_per_second']:.0f} simulations/s"
             if record["simulations_per_second"] else ""))
    print(describe_cache(cache, record["tasks"]))


def cmd_cache_info(args: argparse.Namespace) -> None:
    from lfid.data.cache import StatusCache, describe_cache

    root = args.out or (args.cache_dir or default_cache_dir()) / "status"
    print(describe_cache(StatusCache(root, args.actions, tier=args.tier)))


def cmd_data_build(args: argparse.Namespace) -> None:
    from lfid.data.build import balance_table, build_dataset, preset
    from lfid.data.cache import StatusCache
    from lfid.evaluate import parse_shard
    from lfid.tasks import tier_of_setup

    cache_dir = args.cache_dir or default_cache_dir()
    overrides = config_values(args, DATA_FLAGS)
    with _open_pool(args) as pool:
        tasks = tuple(_select_tasks(args, pool)) if (
            args.tasks_per_template or args.templates or args.task_ids) else None
        config = preset(args.data_preset, eval_setup=args.eval_setup, fold=args.fold,
                        split=args.split, tasks=tasks, **overrides)
        status_cache = StatusCache(args.status_cache or cache_dir / "status", config.num_actions,
                                   tier=tier_of_setup(config.eval_setup))
        # The name is joined whole: Path / a + b would add b to the Path.
        name = (f"{args.data_preset}-{config.eval_setup}-{config.fold}-{config.split}"
                + (f"-{len(tasks)}tasks" if tasks else ""))
        out = args.out or cache_dir.parent / "datasets" / name
        manifest = build_dataset(config, out, status_cache, pool,
                                 shard=parse_shard(args.shard), progress=not args.quiet,
                                 samples_root=args.samples or cache_dir.parent / "samples")
    if manifest is None:
        print(f"this shard's tasks are done; the dataset at {out} is complete when every "
              f"shard's are")
        return
    print(balance_table(manifest))
    print(f"dataset: {out}")


def cmd_demo(args: argparse.Namespace) -> None:
    from lfid.demo import DEMO_SCALE, run_demo

    cache_dir = args.cache_dir or default_cache_dir()
    report = run_demo(args.home or cache_dir.parent, cache_dir, num_workers=args.workers,
                      dry_run=args.dry_run, scale=_scale(DEMO_SCALE, args.families))
    if report is not None:
        print(report.read_text())
        print(f"report: {report}")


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


def cmd_experiment(args: argparse.Namespace) -> None:
    from lfid.experiment import load_experiment, run_experiment
    from lfid.report.experiments import write_report

    experiment = load_experiment(args.experiment)
    folds = _csv(args.folds)
    try:
        folds = tuple(int(f) for f in folds) if folds else None
    except ValueError:
        raise LfidError(f"--folds takes comma-separated fold numbers 0..9, got {args.folds!r}.") from None
    pretrained = _family_sources(args.pretrained)
    slurm = None
    if args.slurm is not None:
        from lfid.experiment import SlurmSettings

        slurm = SlurmSettings(partition=args.slurm or None, account=args.slurm_account)
    cache_dir = args.cache_dir or default_cache_dir()
    home = args.home or cache_dir.parent
    with _open_pool(args) as pool:
        folder, _ = run_experiment(experiment, _scale(args.scale, args.families), home, cache_dir, pool,
                                   setups=_csv(args.setups), folds=folds,
                                   progress=not args.quiet, dry_run=args.dry_run,
                                   pretrained=pretrained, compile=args.compile,
                                   ray=args.ray is not None, gpus_per_cell=args.gpus_per_cell,
                                   holdout="dev" if args.tune else "test", slurm=slurm)
    if not args.dry_run:
        report = write_report([folder / "record.json"], folder / "report.md")
        print(f"report: {report}")


def cmd_report(args: argparse.Namespace) -> None:
    from lfid.report.experiments import write_report

    home = args.home or default_cache_dir().parent
    records = args.records or sorted((home / "experiments").glob("*/record.json"))
    if not records:
        raise LfidError(f"No experiment records under {home / 'experiments'}; run "
                        f"`lfid experiment` first or pass record.json paths.")
    report = write_report(records, args.out or home / "experiments" / "report.md")
    print(f"report: {report}")


def cmd_heatmap(args: argparse.Namespace) -> None:
    from lfid.report.heatmap import task_map, write_heatmaps

    scorer = None
    if args.run is not None:
        from lfid.scoring import ModelScorer

        scorer = ModelScorer(args.run)
    with _open_pool(args) as pool:
        tasks = _select_tasks(args, pool)
        maps = [task_map(t, pool, scorer, args.actions) for t in tasks]
    beside_run = args.run is not None and not str(args.run).startswith("hf:")
    out = args.out or (Path(args.run) / "heatmaps.png" if beside_run else Path("heatmaps.png"))
    print(f"heat maps: {write_heatmaps(maps, out, threshold=args.threshold)}")


def cmd_strip(args: argparse.Namespace) -> None:
    from lfid.report.samples import write_prediction_strip

    path = write_prediction_strip(args.run, args.dataset,
                                  args.out or Path(args.run) / "predictions.png", rows=args.rows,
                                  seed=args.seed)
    print(f"prediction strip: {path}")


def cmd_data_show(args: argparse.Namespace) -> None:
    from lfid.report.samples import write_sample_grid

    path = write_sample_grid(args.dataset, args.out or Path(args.dataset) / "samples.png",
                             rows=args.rows, seed=args.seed)
    print(f"sample grid: {path}")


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


def cmd_train(args: argparse.Namespace) -> None:
    from lfid.train import preset_config, train

    model_config = {"preset": args.model_size or args.recipe, **_model_options(args)}
    if args.pretrained is not None:
        model_config["pretrained"] = None if args.pretrained == "none" else args.pretrained
    fields = config_values(args, TRAIN_FLAGS)
    if fields.get("grad_clip") == "none":  # a number, or "none": no clipping
        fields["grad_clip"] = None
    for name in ("dev_data", "test_data"):
        if name in fields:
            fields[name] = str(fields[name])
    fields.setdefault("num_frames", 1)
    config = preset_config(args.recipe, train_data=str(args.train_data), model=args.model,
                           model_config=model_config, **fields)
    out = args.out or default_cache_dir().parent / "runs" / f"{args.model.replace(':', '-')}-{args.recipe}"
    summary = train(config, out, resume=args.resume, progress=not args.quiet,
                    loader_workers=args.loader_workers)
    state = "interrupted; run the same command to resume" if summary["interrupted"] else "done"
    print(f"{state}: {summary['steps']}/{summary['total_steps']} steps in {summary['seconds']} s "
          f"on {summary['device']}; run: {out}")


def _baseline_scorer(args: argparse.Namespace, cache_dir: Path, fold, test_tasks, candidates: int):
    """The registered scorer ``--scorer`` (lfid.scorers), given the training
    tasks' statuses where it learns from them."""
    from lfid.evaluate import memorize_training_split
    from lfid.scorers import ScorerContext, build_scorer, scorer_entry, with_statuses

    entry = scorer_entry(args.scorer)
    context = ScorerContext(fold.eval_setup, fold.fold, tuple(test_tasks), candidates,
                            seed=args.seed, online=args.online)
    if entry.learns_from_statuses:
        from lfid.data.cache import StatusCache
        from lfid.tasks import tier_of_setup

        cache = StatusCache(args.status_cache or cache_dir / "status", candidates,
                            tier=tier_of_setup(fold.eval_setup))
        learned_from = memorize_training_split(args.split)
        context = with_statuses(context, cache, fold.split(learned_from), learned_from)
    return build_scorer(args.scorer, context)


def _model_scorer(args: argparse.Namespace):
    """The scorer of ``--run``: DQN-O where ``--online`` asks for it."""
    from lfid.scoring import ModelScorer, OnlineDqnScorer

    if args.online is None:
        return ModelScorer(args.run, mirror=args.mirror)
    if args.online != int(args.online) or args.mirror:
        raise LfidError("--online with --run takes a whole number of fine-tune iterations, "
                        "without --mirror.")
    return OnlineDqnScorer(args.run, finetune_iterations=int(args.online))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from lfid.evaluate import EvalConfig, evaluate, parse_shard, summary_table
    from lfid.experiment.stages import eval_folder_name
    from lfid.export import record_evaluation
    from lfid.tasks import get_fold

    cache_dir = args.cache_dir or default_cache_dir()
    # A run is loaded (and checked) before the simulator starts: a bad
    # folder is refused in a second, not after the pool's start-up.
    model_scorer = _model_scorer(args) if args.run is not None else None
    with _open_pool(args) as pool:
        fold = get_fold(args.eval_setup, args.fold)
        split = fold.split(args.split)
        # The same selectors as every command; a subset must lie in the split.
        narrowed = args.task_ids or args.templates or args.tasks_per_template
        config = EvalConfig(eval_setup=args.eval_setup, fold=args.fold, split=args.split,
                            **config_values(args, ("candidates", "lookahead")),
                            tasks=tuple(_select_tasks(args, pool)) if narrowed else None,
                            shard=parse_shard(args.shard))
        scorer = model_scorer or _baseline_scorer(args, cache_dir, fold, config.tasks or split,
                                              config.candidates)
        # Named as the runner names its evaluations, in the same store: an
        # experiment that needs this one finds it done, and this finds theirs.
        out = args.out or cache_dir.parent / "store" / "eval" / eval_folder_name(scorer, config)
        results = evaluate(scorer, config, pool, out, progress=not args.quiet)
    if model_scorer is not None:  # noted in a run folder, for `lfid export`
        record_evaluation(model_scorer.run, Path(out) / "results.json")
    print(summary_table(results))
    print(f"results: {Path(out) / 'results.json'}")


def cmd_merge(args: argparse.Namespace) -> None:
    from lfid.evaluate import RESULTS_NAME, merge_results, summary_table
    from lfid.files import write_json_atomic

    results = merge_results(args.shards)
    write_json_atomic(args.out / RESULTS_NAME, results, indent=1)
    print(summary_table(results))
    print(f"results: {args.out / RESULTS_NAME}")


def cmd_archive(args: argparse.Namespace) -> None:
    from lfid.experiment.archive import archive_record

    out = archive_record(args.record, args.out)
    print(f"archived {args.record} -> {out} (compare from it: lfid compare {out}:CELL "
          f"--against {out}:OTHER)")


def cmd_export(args: argparse.Namespace) -> None:
    from lfid.export import export_run, push_export
    from lfid.hub import upload_command

    out = export_run(args.run, args.out, evaluations=args.evaluations or (),
                     overwrite=args.overwrite)
    if args.push is None:
        print(f"exported {args.run} -> {out} (publish: lfid export ... --push OWNER/NAME, or "
              f"{upload_command('OWNER/NAME', out)})")
        return
    url = push_export(out, args.push, private=args.private)
    print(f"exported {args.run} -> {out}, pushed to {args.push}: {url}")


def cmd_models(args: argparse.Namespace) -> None:
    from lfid.models.registry import describe_families

    rows = describe_families()
    width = max(len(r[0]) for r in rows)
    for name, kind, source, options in rows:
        print(f"{name:<{width}}  {kind:<5}  {source}\n{'':<{width}}  options: "
              f"{', '.join(options) or '(none declared)'}")


def cmd_scorers(args: argparse.Namespace) -> None:
    from lfid.scorers import scorer_entry, scorer_names

    entries = [scorer_entry(name) for name in scorer_names()]
    width = max(len(e.name) for e in entries)
    for entry in entries:
        needs = [what for what, flag in (("training statuses", entry.learns_from_statuses),
                                         ("online", entry.online), ("seeded", entry.seeded))
                 if flag]
        print(f"{entry.name:<{width}}  {entry.source}{'  [' + ', '.join(needs) + ']' if needs else ''}"
              f"\n{'':<{width}}  {entry.summary}")


def cmd_compare(args: argparse.Namespace) -> None:
    from lfid.statistics import compare, load_side, summary_lines

    if args.resamples is not None or args.seed is not None:
        print("lfid: note: --resamples and --seed are no longer used (the interval is a closed "
              "form, the same every run); they go after this release.", file=sys.stderr)
    a = load_side(args.name or "A", args.evaluations)
    b = load_side(args.against_name or "B", args.against)
    lenders = [load_side(str(spec), [spec]) for spec in args.borrow_seed_variance or ()]
    comparison = compare(a, b, pair_seeds=args.pair_seeds, clustered=args.clustered,
                         borrow=lenders)
    print("\n".join(summary_lines((a, b), comparison)))


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad flag answered in one line (the problem and where
    to look), not the usage block; subcommands' parsers are of this class too."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="lfid", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    setup = commands.add_parser("setup", help="create and verify the Python 3.9 simulator venv")
    setup.add_argument("--venv", type=Path, default=None,
                       help="where to create it (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)")
    setup.add_argument("--force", action="store_true", help="rebuild even if it looks fine")
    setup.set_defaults(handler=cmd_setup)

    showcase = commands.add_parser("showcase", help="simulate standard actions on a few tasks")
    showcase.add_argument("--eval-setup", default="ball_within_template", choices=EVAL_SETUPS,
                          help="the eval setup whose test tasks are shown (default "
                               "ball_within_template)")
    showcase.add_argument("--fold", type=int, default=0, choices=range(10), metavar="0..9",
                          help="the fold (default 0)")
    showcase.add_argument("--tasks-per-template", type=_positive_int, default=2,
                          help="test tasks of each template (default 2)")
    showcase.add_argument("--actions", type=_positive_int, default=200,
                          help="the first N standard actions simulated per task (default 200)")
    _add_pool_args(showcase)
    showcase.set_defaults(handler=cmd_showcase)

    evaluate = commands.add_parser("evaluate", help="AUCCESS of a scorer with the official protocol")
    evaluate.add_argument("--scorer", default="random",
                          help="a registered scorer (`lfid scorers` lists them, outside "
                               "packages' too): random: PHYRE's RAND baseline as PHYRE ran it "
                               "(the standard order, no seed); random-shuffled: a fresh order "
                               "per task (--seed); mem: PHYRE's memorisation baseline, learned "
                               "from train+dev for --split test, train for dev (needs a status "
                               "cache of those tasks with --candidates actions)")
    evaluate.add_argument("--run", type=Path, default=None,
                          help="score with a trained model: a run folder from `lfid train`, a "
                               "folder from `lfid export`, or hf:OWNER/NAME (a Hub repo in the "
                               "local Hugging Face cache)")
    evaluate.add_argument("--status-cache", type=Path, default=None,
                          help="status cache root for mem (default: $LFID_HOME/cache/status)")
    _add_task_args(evaluate, default_split="test", splits=("train", "dev", "test"))
    config_flags(evaluate, EvalConfig, ("candidates", "lookahead"),
                 default_is="PHYRE's protocol")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of random-shuffled")
    evaluate.add_argument("--online", type=float, default=None, metavar="N",
                          help="PHYRE's online agents, which learn from each test task's "
                               "attempts in turn: with --run of a DQN, fine-tune N iterations "
                               "after each task (DQN-O; PHYRE: 5 on cross); with --scorer mem, "
                               "a test-simulation weight N (MEM-O; PHYRE: 10 ball cross, 1 "
                               "two-ball cross)")
    evaluate.add_argument("--mirror", action="store_true",
                          help="with --run: score each candidate by the mean logit of its input "
                               "and the input's left-right mirror (for models trained on "
                               "mirrored scenes)")
    evaluate.add_argument("--shard", default=None,
                          help="i/N: evaluate every N-th task from i (default: RANK/WORLD_SIZE "
                               "under torchrun, else all)")
    evaluate.add_argument("--out", type=Path, default=None,
                          help="output folder (default: $LFID_HOME/store/eval/SCORER-SETUP-HASH, where "
                               "experiments find it)")
    evaluate.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_pool_args(evaluate, ray=True)
    evaluate.set_defaults(handler=cmd_evaluate)

    cache = commands.add_parser("cache", help="the status cache").add_subparsers(
        dest="cache_command", required=True, metavar="ACTION")
    cache_build = cache.add_parser("build", help="statuses of the first N standard actions per task")
    _add_task_args(cache_build, default_split="train+dev", every_task=True)
    cache_build.add_argument("--actions", type=_positive_int, default=1000,
                             help="N, the first standard actions per task (up to 100000)")
    cache_build.add_argument("--shard", default=None, help="i/N: build every N-th task from i")
    cache_build.add_argument("--out", type=Path, default=None,
                             help="cache root (default: $LFID_HOME/cache/status)")
    cache_build.add_argument("--no-official", action="store_true",
                             help="simulate even where phyre's own 100k cache is on disk")
    cache_build.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_pool_args(cache_build, ray=True)
    cache_build.set_defaults(handler=cmd_cache_build)
    cache_info = cache.add_parser("info", help="what a status cache holds, per template")
    cache_info.add_argument("--actions", type=_positive_int, default=1000,
                            help="the cache of the first N standard actions (default 1000)")
    cache_info.add_argument("--tier", default="ball", choices=("ball", "two_balls"),
                            help="the action tier of the cache's tasks (default ball)")
    cache_info.add_argument("--out", type=Path, default=None,
                            help="cache root (default: $LFID_HOME/cache/status)")
    cache_info.add_argument("--cache-dir", type=Path, default=None,
                            help="the cache folder whose status/ is the root (default: "
                                 "$LFID_HOME/cache)")
    cache_info.set_defaults(handler=cmd_cache_info)

    data = commands.add_parser("data", help="sample datasets").add_subparsers(
        dest="data_command", required=True, metavar="ACTION")
    data_build = data.add_parser("build", help="frames of chosen solved/unsolved actions per task")
    data_build.add_argument("--data-preset", default="cpu", choices=tuple(DATA_PRESETS),
                            help="the data preset whose settings the flags below override "
                                 "(paper-lfi, paper-lfd: the paper's; rpin: RPIN's; cpu-lfi, "
                                 "cpu-lfd: the CPU miniature's; default cpu)")
    renamed(data_build, "--preset", "--data-preset", dest="data_preset",
            choices=tuple(DATA_PRESETS))
    _add_task_args(data_build, default_split="train")
    config_flags(data_build, DataConfig, DATA_FLAGS, default_is="the data preset's",
                 flag_names={"num_actions": "actions"})
    data_build.add_argument("--status-cache", type=Path, default=None, help="status cache root")
    data_build.add_argument("--shard", default=None, help="i/N: build every N-th task from i")
    data_build.add_argument("--out", type=Path, default=None, help="dataset folder")
    data_build.add_argument("--samples", type=Path, default=None,
                            help="the sample store, shared by every dataset built into it "
                                 "(default: samples/ under the lfid home)")
    data_build.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_pool_args(data_build, ray=True)
    data_build.set_defaults(handler=cmd_data_build)
    data_show = data.add_parser("show", help="a PNG grid of samples")
    data_show.add_argument("dataset", type=Path, help="a dataset folder (lfid data build)")
    data_show.add_argument("--out", type=Path, default=None,
                           help="PNG path (default DATASET/samples.png)")
    data_show.add_argument("--rows", type=_positive_int, default=8,
                           help="rows of samples, half solved, half not (default 8)")
    data_show.add_argument("--seed", type=int, default=0, help="which samples are drawn")
    data_show.set_defaults(handler=cmd_data_show)

    train_cmd = commands.add_parser("train", help="train a model (one loop for every model)")
    train_cmd.add_argument("--model", default="vit",
                           help="vit, swin, beit, pixel-resnet, timm:<any timm model name> "
                                "(LfI); timesformer, video-resnet (GD, with --input clip); predrnn, ad "
                                "(AD; --classifier video-resnet for the video CNN); "
                                "dqn (PHYRE's DQN, with --input scene)")
    train_cmd.add_argument("--recipe", default="cpu", choices=tuple(TRAIN_PRESETS),
                           help="the training recipe whose settings the flags below override "
                                "(paper: Adam 1e-4 -> 1e-6, 10 epochs, batch 128; cpu: the CPU "
                                "miniature's)")
    train_cmd.add_argument("--model-size", default=None, choices=MODEL_SIZES,
                           help="the model's size: paper (the base models at 224 px) or cpu "
                                "(tiny, 64 px); default: the recipe's name")
    renamed(train_cmd, "--preset", "--recipe and --model-size", dest="recipe",
            also=("model_size",), choices=tuple(TRAIN_PRESETS))
    train_cmd.add_argument("--train-data", dest="train_data", type=Path, required=True,
                           help=field_docs(TrainConfig)["train_data"])
    config_flags(train_cmd, TrainConfig, TRAIN_FLAGS, default_is="the recipe's",
                 choices={"input": INPUTS, "precision": PRECISIONS},
                 types={"grad_clip": _grad_clip, "dev_data": Path, "test_data": Path})
    train_cmd.add_argument("--pretrained", default=None,
                           help="hub, none, or a local weights file or folder; for --model ad: "
                                "a predrnn run to start the predictor from")
    train_cmd.add_argument("--freeze-predictor", action="store_true",
                           help="--model ad: keep the pretrained predictor fixed (serial schedule)")
    train_cmd.add_argument("--alpha", type=float, default=1.0,
                           help="--model ad: weight of the dynamics loss (parallel schedule)")
    train_cmd.add_argument("--beta", type=float, default=1.0,
                           help="--model ad: weight of the BCE loss (parallel schedule)")
    train_cmd.add_argument("--classifier", default=None, choices=VIDEO_CLASSIFIERS,
                           help="--model ad: the video classifier on the predicted clip "
                                "(default timesformer, the paper's)")
    train_cmd.add_argument("--loader-workers", type=int, default=0, metavar="N",
                           help="DataLoader processes that read the batches (default 0: one "
                                "background thread); the batches do not depend on it")
    train_cmd.add_argument("--resume", default="auto", choices=("auto", "never"),
                           help="auto: continue from the run's checkpoint if it has one; never: "
                                "refuse a folder that holds one")
    train_cmd.add_argument("--out", type=Path, default=None,
                           help="run folder (default: $LFID_HOME/runs/MODEL-RECIPE)")
    train_cmd.add_argument("--quiet", action="store_true", help="no progress bar")
    train_cmd.set_defaults(handler=cmd_train)

    demo = commands.add_parser("demo", help="the CPU demo: cache, data, ViT and GD, evaluation, report")
    demo.add_argument("--home", type=Path, default=None,
                      help="where the store and experiments live (default $LFID_HOME)")
    _add_families_flag(demo)
    demo.add_argument("--dry-run", action="store_true",
                      help="check the demo's configuration and list what would run")
    demo.add_argument("--workers", type=_positive_int, default=None,
                      help="simulator worker processes (default: all cores)")
    demo.add_argument("--cache-dir", type=Path, default=None,
                      help="where status caches live (default: $LFID_HOME/cache)")
    demo.set_defaults(handler=cmd_demo)

    experiment = commands.add_parser(
        "experiment", help="run an experiment file: cache, data, train, evaluate per cell; report")
    experiment.add_argument("experiment",
                            help="a YAML file, or a name in configs/experiments (exp1 .. exp5, "
                                 "demo, tiers, action-input, tune-cpu, tune-resnets, tune-video, "
                                 "tune-video-levers, check-fold1)")
    experiment.add_argument("--scale", default="cpu", choices=SCALE_NAMES,
                            help="the scale: cpu (the CPU miniature: tiny models, a task subset) "
                                 "or paper (the paper's models, data and folds); default cpu")
    renamed(experiment, "--preset", "--scale", dest="scale", choices=SCALE_NAMES)
    experiment.add_argument("--setups", default=None,
                            help="comma-separated: within, cross, 2b-within, 2b-cross (default: "
                                 "the file's)")
    experiment.add_argument("--folds", default=None,
                            help="comma-separated folds, e.g. 0,1,2 (default: all ten at "
                                 "--preset paper, the file's at cpu)")
    experiment.add_argument("--pretrained", action="append", default=None, metavar="FAMILY=SOURCE",
                            help="weights for every cell of a model family: hub, none, or a "
                                 "local file or folder, e.g. vit=/weights/vit.safetensors or "
                                 "timesformer=/weights/k600 (AD cells take their classifier's, "
                                 "timesformer's unless the cell names another); "
                                 "repeat per family")
    experiment.add_argument("--compile", action="store_true",
                            help="torch.compile every trained cell")
    experiment.add_argument("--gpus-per-cell", type=int, default=None, metavar="G",
                            help="with --ray or --slurm: GPUs each training cell asks for (DDP "
                                 "over them); default the scale's: 1 at paper, 0 at cpu")
    experiment.add_argument("--slurm", nargs="?", const="", default=None, metavar="PARTITION",
                            help="train the cells as Slurm jobs through submitit (needs pip "
                                 "install 'lfid[slurm]'), on PARTITION or the cluster's default; "
                                 "the home must be on a file system every node sees")
    experiment.add_argument("--slurm-account", default=None, help="with --slurm: the account")
    experiment.add_argument("--home", type=Path, default=None,
                            help="where the store and experiments live (default $LFID_HOME)")
    experiment.add_argument("--dry-run", action="store_true",
                            help="validate the file and list the stages that would run")
    _add_families_flag(experiment)
    experiment.add_argument("--tune", action="store_true",
                            help="tune a recipe without touching the test tasks: train on the "
                                 "fold's train split, test on its dev split; the record goes to "
                                 "<name>-<preset>-dev")
    experiment.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_pool_args(experiment, ray=True)
    experiment.set_defaults(handler=cmd_experiment)

    report = commands.add_parser("report", help="Markdown + PNG report from stored experiment records")
    report.add_argument("records", type=Path, nargs="*",
                        help="record.json files or their folders (default: every experiment under "
                             "$LFID_HOME)")
    report.add_argument("--home", type=Path, default=None,
                        help="whose experiments/ to report (default $LFID_HOME)")
    report.add_argument("--out", type=Path, default=None,
                        help="Markdown path (default $LFID_HOME/experiments/report.md)")
    report.set_defaults(handler=cmd_report)

    heatmap = commands.add_parser("heatmap", help="P(success | action) maps: truth beside a model")
    _add_task_args(heatmap, default_split="test", every_task=True)
    heatmap.add_argument("--run", type=Path, default=None,
                         help="a run whose predicted map to show (an LfI or AD model): a run "
                              "folder, an exported folder or hf:OWNER/NAME")
    heatmap.add_argument("--actions", type=_positive_int, default=10_000,
                         help="the first N standard actions (default 10000)")
    heatmap.add_argument("--threshold", type=float, default=0.8,
                         help="show actions the model rates above this likelihood")
    heatmap.add_argument("--out", type=Path, default=None, help="PNG path")
    _add_pool_args(heatmap)
    heatmap.set_defaults(handler=cmd_heatmap)

    strip = commands.add_parser("strip", help="PNG of predicted vs true frames of a predrnn/ad run")
    strip.add_argument("run", type=Path, help="a predrnn or ad run folder")
    strip.add_argument("dataset", type=Path, help="a dataset with at least 4 frames")
    strip.add_argument("--out", type=Path, default=None, help="PNG path (default RUN/predictions.png)")
    strip.add_argument("--rows", type=_positive_int, default=4,
                       help="samples shown, one a row (default 4)")
    strip.add_argument("--seed", type=int, default=0, help="which samples are drawn")
    strip.set_defaults(handler=cmd_strip)

    export = commands.add_parser(
        "export", help="write a run as a self-contained Hugging Face model folder (safetensors)")
    export.add_argument("run", type=Path, help="a run folder from `lfid train` or `lfid experiment`")
    export.add_argument("out", type=Path,
                        help="the folder to write: a new or empty folder, or an earlier export "
                             "with --overwrite")
    export.add_argument("--overwrite", action="store_true",
                        help="replace an earlier lfid export at OUT (atomically; a folder with "
                             "other files is never replaced)")
    export.add_argument("--push", default=None, metavar="OWNER/NAME",
                        help="then upload the folder to this Hub model repo (created if missing; "
                             "log in first with `hf auth login`)")
    export.add_argument("--private", action="store_true", help="with --push: a private repo")
    export.add_argument("--evaluations", type=Path, nargs="+", default=None,
                        help="evaluation folders of the run to include (default: every "
                             "evaluation of it in its store)")
    export.set_defaults(handler=cmd_export)

    archive = commands.add_parser(
        "archive", help="copy an experiment's record with its per-task results and heat maps "
                        "to a folder of its own (a few KiB per evaluation, to keep or commit)")
    archive.add_argument("record", type=Path,
                         help="a record.json of `lfid experiment`, or its folder "
                              "($LFID_HOME/experiments/NAME/)")
    archive.add_argument("out", type=Path, help="the folder to write (its archive is replaced)")
    archive.set_defaults(handler=cmd_archive)

    models = commands.add_parser(
        "models", help="every model family lfid knows, its input and where it came from")
    models.set_defaults(handler=cmd_models)

    scorers = commands.add_parser(
        "scorers", help="every registered scorer (agent), what it needs and where it came from")
    scorers.set_defaults(handler=cmd_scorers)

    compare_cmd = commands.add_parser(
        "compare", help="AUCCESS of A minus B with a 95 %% interval over seeds and test tasks")
    compare_cmd.add_argument("evaluations", type=Path, nargs="+",
                             help="side A: evaluation folders (or results.json), one per seed "
                                  "and fold, or RECORD:CELL (every seed of an experiment "
                                  "record's cell; RECORD a record.json or its folder, e.g. "
                                  ".lfid/experiments/demo-cpu-cnn/record.json:vit)")
    compare_cmd.add_argument("--against", type=Path, nargs="+", required=True,
                             help="side B: evaluation folders of the same tasks, or RECORD:CELL")
    compare_cmd.add_argument("--name", default=None, help="side A's name in the verdict")
    compare_cmd.add_argument("--against-name", default=None, help="side B's name in the verdict")
    compare_cmd.add_argument("--pair-seeds", action="store_true",
                             help="seed i of A and seed i of B belong together (the same data "
                                  "order or initial weights: a lever against its baseline)")
    compare_cmd.add_argument("--clustered", action="store_true",
                             help="templates, not tasks, are the sampled unit: the interval is "
                                  "about new templates")
    compare_cmd.add_argument("--borrow-seed-variance", nargs="+", default=None,
                             metavar="RECORD:CELL",
                             help="multi-seed cells (of the same model family) whose pooled seed "
                                  "variance a one-seed side borrows (at least 4 degrees of "
                                  "freedom); without it a one-seed side's interval covers tasks "
                                  "only")
    compare_cmd.add_argument("--resamples", type=_positive_int, default=None,
                             help=argparse.SUPPRESS)  # the bootstrap's; no longer used
    compare_cmd.add_argument("--seed", type=int, default=None, help=argparse.SUPPRESS)
    compare_cmd.set_defaults(handler=cmd_compare)

    merge = commands.add_parser("merge", help="join sharded evaluations into one results.json")
    merge.add_argument("out", type=Path, help="folder for the merged results.json")
    merge.add_argument("shards", type=Path, nargs="+", help="the shards' results.json files")
    merge.set_defaults(handler=cmd_merge)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.handler(args)
    except LfidError as error:
        print(f"lfid: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lfid: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except Exception as error:  # a bug, not bad input: one line here, the traceback in a log
        log = _crash_log()
        first = (str(error).strip().splitlines() or [""])[0][:160]
        print(f"lfid: internal error ({type(error).__name__}: {first}); the traceback is in "
              f"{log}; please report it with that file.", file=sys.stderr)
        return 1
    return 0


def _crash_log() -> Path:
    """Write the current exception's traceback to $LFID_HOME/logs (else the
    temporary folder); the file's path."""
    import tempfile
    import traceback

    text = traceback.format_exc()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for folder in (default_cache_dir().parent / "logs", Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"lfid-crash-{stamp}-{os.getpid()}.log"
            path.write_text(text)
            return path
        except OSError:
            continue
    return Path("(no writable folder for the log)")


if __name__ == "__main__":
    sys.exit(main())
