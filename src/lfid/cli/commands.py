"""What each command does, given its options object (``lfid.cli.options``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from lfid.cli import options as o
from lfid.cli.options import DATA_FIELDS, EVAL_FIELDS, TRAIN_FIELDS, flag_values
from lfid.cli.shared import (_csv, _family_sources, _model_options, _open_pool, _scale,
                             _select_tasks)
from lfid.errors import LfidError
from lfid.paths import default_cache_dir, default_sim_venv


def cmd_setup(args: o.SetupOptions) -> None:
    from lfid.sim.setup import setup_sim_env

    setup_sim_env(args.venv or default_sim_venv(), force=args.force)


def cmd_showcase(args: o.ShowcaseOptions) -> None:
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


def cmd_cache_build(args: o.CacheBuildOptions) -> None:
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
                                    use_official=not args.no_official, progress=not args.quiet,
                                    use_shipped=not args.no_shipped)
    print(f"{len(record['built'])} tasks built ({record['source']}), "
          f"{len(record['tasks']) - len(record['built'])} already there, {record['seconds']} s"
          + (f", {record['simulations_per_second']:.0f} simulations/s"
             if record["simulations_per_second"] else ""))
    print(describe_cache(cache, record["tasks"]))


def cmd_cache_info(args: o.CacheInfoOptions) -> None:
    from lfid.data.cache import StatusCache, describe_cache

    root = args.out or (args.cache_dir or default_cache_dir()) / "status"
    print(describe_cache(StatusCache(root, args.actions, tier=args.tier)))


def cmd_data_build(args: o.DataBuildOptions) -> None:
    from lfid.data.build import balance_table, build_dataset, preset
    from lfid.data.cache import StatusCache
    from lfid.evaluate import parse_shard
    from lfid.experiment.plan import data_folder
    from lfid.experiment.stages import samples_root, store_of
    from lfid.tasks import tier_of_setup

    cache_dir = args.cache_dir or default_cache_dir()
    overrides = flag_values(args, DATA_FIELDS)
    with _open_pool(args) as pool:
        tasks = tuple(_select_tasks(args, pool)) if (
            args.tasks_per_template or args.templates or args.task_ids) else None
        config = preset(args.data_preset, eval_setup=args.eval_setup, fold=args.fold,
                        split=args.split, tasks=tasks, **overrides)
        status_cache = StatusCache(args.status_cache or cache_dir / "status", config.num_actions,
                                   tier=tier_of_setup(config.eval_setup))
        # The store, named as the experiments name datasets: they find it.
        store = store_of(cache_dir.parent)
        out = args.out or data_folder(store, config)
        manifest = build_dataset(config, out, status_cache, pool,
                                 shard=parse_shard(args.shard), progress=not args.quiet,
                                 samples_root=args.samples or samples_root(store))
    if manifest is None:
        print(f"this shard's tasks are done; the dataset at {out} is complete when every "
              f"shard's are")
        return
    print(balance_table(manifest))
    print(f"dataset: {out}")


def cmd_demo(args: o.DemoOptions) -> None:
    from lfid.demo import DEMO_SCALE, run_demo

    cache_dir = args.cache_dir or default_cache_dir()
    report = run_demo(args.home or cache_dir.parent, cache_dir, num_workers=args.workers,
                      dry_run=args.dry_run, scale=_scale(DEMO_SCALE, args.families),
                      train_processes=args.train_processes)
    if report is not None:
        print(report.read_text())
        print(f"report: {report}")


def cmd_experiment(args: o.ExperimentCommand) -> None:
    from dataclasses import replace

    from lfid.experiment import load_experiment, run_experiment
    from lfid.experiment.options import ExperimentOptions, SlurmSettings, load_options
    from lfid.report.experiments import write_report

    # The options file first (checked before anything runs), then the flags given over it.
    options = load_options(args.options) if args.options else ExperimentOptions()
    experiment = load_experiment(args.experiment)
    folds = _csv(args.folds)
    try:
        folds = tuple(int(f) for f in folds) if folds else None
    except ValueError:
        raise LfidError(f"--folds takes comma-separated fold numbers 0..9, got "
                        f"{args.folds!r}.") from None
    slurm = None
    if args.slurm_account is not None and args.slurm is None:
        raise LfidError("--slurm-account is an option of --slurm.")
    if args.slurm is not None:
        slurm = SlurmSettings(partition=args.slurm or None, account=args.slurm_account)
    options = options.overridden(
        setups=_csv(args.setups), folds=folds, cells=_csv(args.cells),
        progress=False if args.quiet else None,
        dry_run=args.dry_run or None, pretrained=_family_sources(args.pretrained) or None,
        compile=args.compile or None, ray=(args.ray is not None) or None,
        gpus_per_cell=args.gpus_per_cell, holdout="dev" if args.tune else None, slurm=slurm,
        train_processes=args.train_processes)
    if options.ray and args.ray is None:  # the file asks for Ray: simulate there too
        args = replace(args, ray="auto")
    cache_dir = args.cache_dir or default_cache_dir()
    home = args.home or cache_dir.parent
    with _open_pool(args) as pool:
        folder, _ = run_experiment(experiment, _scale(args.scale, args.families), home,
                                   cache_dir, pool, options)
    if not options.dry_run:
        report = write_report([folder / "record.json"], folder / "report.md")
        print(f"report: {report}")


def cmd_report(args: o.ReportOptions) -> None:
    from lfid.report.experiments import write_report

    home = args.home or default_cache_dir().parent
    records = args.records or sorted((home / "experiments").glob("*/record.json"))
    if not records:
        raise LfidError(f"No experiment records under {home / 'experiments'}; run "
                        f"`lfid experiment` first or pass record.json paths.")
    report = write_report(records, args.out or home / "experiments" / "report.md")
    print(f"report: {report}")


def cmd_heatmap(args: o.HeatmapOptions) -> None:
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


def cmd_strip(args: o.StripOptions) -> None:
    from lfid.report.samples import write_prediction_strip

    path = write_prediction_strip(args.run, args.dataset,
                                  args.out or Path(args.run) / "predictions.png", rows=args.rows,
                                  seed=args.seed)
    print(f"prediction strip: {path}")


def cmd_data_show(args: o.DataShowOptions) -> None:
    from lfid.report.samples import write_sample_grid

    path = write_sample_grid(args.dataset, args.out or Path(args.dataset) / "samples.png",
                             rows=args.rows, seed=args.seed)
    print(f"sample grid: {path}")


def cmd_train(args: o.TrainOptions) -> None:
    from lfid.train import preset_config, train

    model_config = {"preset": args.model_size or args.recipe, **_model_options(args)}
    if args.pretrained is not None:
        model_config["pretrained"] = None if args.pretrained == "none" else args.pretrained
    fields = flag_values(args, TRAIN_FIELDS)
    if fields.get("grad_clip") == "none":  # a number, or "none": no clipping
        fields["grad_clip"] = None
    for name in ("dev_data", "test_data"):
        if name in fields:
            fields[name] = str(fields[name])
    fields.setdefault("num_frames", 1)
    config = preset_config(args.recipe, train_data=str(args.train_data), model=args.model,
                           model_config=model_config, **fields)
    out = args.out or _store_run(config)
    summary = train(config, out, resume=args.resume, progress=not args.quiet,
                    loader_workers=args.loader_workers)
    state = "interrupted; run the same command to resume" if summary["interrupted"] else "done"
    print(f"{state}: {summary['steps']}/{summary['total_steps']} steps in {summary['seconds']} s "
          f"on {summary['device']}; run: {out}")


def _store_run(config) -> Path:
    """Where ``lfid train`` puts a run by default: the store, named as the
    experiments name runs (its training data's setup and fold), so they find it."""
    from lfid.data.dataset import load_manifest
    from lfid.experiment.plan import run_folder
    from lfid.experiment.stages import store_of

    trained_on = load_manifest(config.train_data)["config"]
    return run_folder(store_of(default_cache_dir().parent), config, trained_on["eval_setup"],
                      trained_on["fold"])


def _baseline_scorer(args: o.EvaluateOptions, cache_dir: Path, fold, test_tasks, candidates: int):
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


def _model_scorer(args: o.EvaluateOptions):
    """The scorer of ``--run``: DQN-O where ``--online`` asks for it."""
    from lfid.scoring import ModelScorer, OnlineDqnScorer

    if args.online is None:
        return ModelScorer(args.run, mirror=args.mirror, channels_last=args.channels_last)
    if args.online != int(args.online) or args.mirror:
        raise LfidError("--online with --run takes a whole number of fine-tune iterations, "
                        "without --mirror.")
    return OnlineDqnScorer(args.run, finetune_iterations=int(args.online))


def cmd_evaluate(args: o.EvaluateOptions) -> None:
    from lfid.evaluate import EvalConfig, evaluate, parse_shard
    from lfid.results_file import summary_table
    from lfid.experiment.stages import eval_folder, store_of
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
                            **flag_values(args, EVAL_FIELDS),
                            tasks=tuple(_select_tasks(args, pool)) if narrowed else None,
                            shard=parse_shard(args.shard))
        scorer = model_scorer or _baseline_scorer(args, cache_dir, fold, config.tasks or split,
                                              config.candidates)
        # Named as the runner names its evaluations, in the same store: an
        # experiment that needs this one finds it done, and this finds theirs.
        out = args.out or eval_folder(store_of(cache_dir.parent), scorer, config)
        results = evaluate(scorer, config, pool, out, progress=not args.quiet)
    if model_scorer is not None:  # noted in a run folder, for `lfid export`
        record_evaluation(model_scorer.run, Path(out) / "results.json")
    print(summary_table(results))
    print(f"results: {Path(out) / 'results.json'}")


def cmd_merge(args: o.MergeOptions) -> None:
    from lfid.evaluate import RESULTS_NAME, merge_results
    from lfid.results_file import summary_table
    from lfid.files import write_json_atomic

    results = merge_results(args.shards)
    write_json_atomic(args.out / RESULTS_NAME, results, indent=1)
    print(summary_table(results))
    print(f"results: {args.out / RESULTS_NAME}")


def cmd_archive(args: o.ArchiveOptions) -> None:
    from lfid.experiment.archive import archive_record

    out = archive_record(args.record, args.out)
    print(f"archived {args.record} -> {out} (compare from it: lfid compare {out}:CELL "
          f"--against {out}:OTHER)")


def cmd_export(args: o.ExportOptions) -> None:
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


def cmd_models(args: o.ModelsOptions) -> None:
    from lfid.models.registry import describe_families

    rows = describe_families()
    width = max(len(r[0]) for r in rows)
    for name, kind, source, options in rows:
        print(f"{name:<{width}}  {kind:<5}  {source}\n{'':<{width}}  options: "
              f"{', '.join(options) or '(none declared)'}")


def cmd_scorers(args: o.ScorersOptions) -> None:
    from lfid.scorers import scorer_entry, scorer_names

    entries = [scorer_entry(name) for name in scorer_names()]
    width = max(len(e.name) for e in entries)
    for entry in entries:
        needs = [what for what, flag in (("training statuses", entry.learns_from_statuses),
                                         ("online", entry.online), ("seeded", entry.seeded))
                 if flag]
        print(f"{entry.name:<{width}}  {entry.source}{'  [' + ', '.join(needs) + ']' if needs else ''}"
              f"\n{'':<{width}}  {entry.summary}")


def cmd_compare(args: o.CompareOptions) -> None:
    from lfid.statistics import compare, load_side, summary_lines

    from lfid.experiment.spec import setup_names

    setup = setup_names([args.setup])[0] if args.setup else None
    a = load_side(args.name or "A", args.evaluations, setup, args.fold)
    b = load_side(args.against_name or "B", args.against, setup, args.fold)
    lenders = [load_side(str(spec), [spec]) for spec in args.borrow_seed_variance or ()]
    comparison = compare(a, b, pair_seeds=args.pair_seeds, clustered=args.clustered,
                         borrow=lenders)
    print("\n".join(summary_lines((a, b), comparison)))


