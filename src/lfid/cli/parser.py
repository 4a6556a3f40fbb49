"""Every command's flags, with their help: ``build_parser``."""

from __future__ import annotations

import argparse
from pathlib import Path

from lfid.cli.commands import (cmd_setup, cmd_showcase, cmd_cache_build, cmd_cache_info,
                               cmd_data_build, cmd_demo, cmd_experiment, cmd_report, cmd_heatmap,
                               cmd_strip, cmd_data_show, cmd_train, cmd_evaluate, cmd_merge,
                               cmd_archive, cmd_export, cmd_models, cmd_scorers, cmd_compare)
from lfid.cli.shared import (DATA_FLAGS, OneLineParser, SCALE_NAMES, TRAIN_FLAGS,
                             _add_families_flag, _add_pool_args, _add_task_args, _grad_clip,
                             _positive_int)
from lfid.cli_flags import config_flags, field_docs, renamed
from lfid.data.build import PRESETS as DATA_PRESETS, DataConfig
from lfid.evaluate import EvalConfig
from lfid.tasks import EVAL_SETUPS
from lfid.train_config import (INPUTS, MODEL_SIZES, PRECISIONS, TRAIN_PRESETS, VIDEO_CLASSIFIERS,
                               TrainConfig)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="lfid", description="The lfid command line: one console script, "
                                                    "one subcommand per stage.")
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
    evaluate.add_argument("--channels-last", action=argparse.BooleanOptionalAction, default=None,
                          help="with --run: the model in channels-last memory order (faster "
                               "CPU convolutions, scores equal to float rounding; default: as "
                               "the run trained)")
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
    data_build.add_argument("--out", type=Path, default=None,
                            help="dataset folder (default: $LFID_HOME/store/data/SETUP-SPLIT-HASH, "
                                 "where experiments find it)")
    data_build.add_argument("--samples", type=Path, default=None,
                            help="the sample store, shared by every dataset built into it "
                                 "(default: $LFID_HOME/store/samples, the experiments')")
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
                           help="run folder (default: $LFID_HOME/store/runs/MODEL-SETUP-HASH, "
                                "where experiments find it)")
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
    experiment.add_argument("--options", type=Path, default=None, metavar="YAML",
                            help="a YAML file of the run's options (ExperimentOptions fields: "
                                 "setups, folds, holdout, dry_run, progress, pretrained, "
                                 "compile, ray, slurm, gpus_per_cell); a flag given goes over "
                                 "the file's value")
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


