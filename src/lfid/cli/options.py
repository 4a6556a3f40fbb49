"""Every command's options: one dataclass a command, one field a flag.

tyro (``lfid.cli.parsing``) makes the flags from these classes: a field's
name is its flag (``tasks_per_template`` -> ``--tasks-per-template``), its
annotation the flag's type and choices, the docstring under it the help. A
``bool`` field is a pair, ``--quiet`` / ``--no-quiet``; an ``Optional[bool]``
one too, with None (the recipe's or preset's value) where neither is given.
The train and data commands take the fields of ``TrainConfig`` and
``DataConfig`` themselves (``TRAIN_FIELDS``, ``DATA_FIELDS``), with the help
those classes' docstrings give them, so a config field and its flag cannot
drift apart.

Checks a type cannot say (a positive count) are the classes' ``check``,
which the parser calls before any command runs.
"""

from __future__ import annotations

import ast
import inspect
import re
import textwrap
from dataclasses import dataclass, field, fields, make_dataclass
from pathlib import Path
from typing import Annotated, ClassVar, Literal, Optional, Union, get_type_hints

import tyro

from lfid.data.build import PRESETS as DATA_PRESETS, DataConfig
from lfid.errors import LfidError
from lfid.evaluate import EvalConfig
from lfid.experiment.spec import FAMILY_SETS, SCALES, SETUP_ALIASES
from lfid.tasks import EVAL_SETUPS, FOLDS, TIERS
from lfid.train_config import (INPUTS, MODEL_SIZES, PRECISIONS, TRAIN_PRESETS,
                               VIDEO_CLASSIFIERS, TrainConfig)

Positional = tyro.conf.Positional
Repeated = tyro.conf.UseAppendAction
# The choices of a flag are the project's own tables (a new data preset or
# recipe is a new choice); Literal of a tuple spells each of its items.
Fold = Literal[FOLDS]
EvalSetup = Literal[EVAL_SETUPS]
SetupName = Literal[tuple(SETUP_ALIASES) + EVAL_SETUPS]
Scale = Literal[tuple(SCALES)]
Families = Literal[tuple(FAMILY_SETS)]
DataPreset = Literal[tuple(DATA_PRESETS)]
Recipe = Literal[tuple(TRAIN_PRESETS)]
ModelSize = Literal[MODEL_SIZES]
VideoClassifier = Literal[VIDEO_CLASSIFIERS]
Tier = Literal[TIERS]

# The config fields each command takes as flags.
TRAIN_FIELDS = ("dev_data", "test_data", "input", "num_frames", "epochs", "max_steps",
                "batch_size", "lr", "lr_min", "warmup", "weight_decay", "grad_clip", "ema",
                "micro_batch", "grad_checkpointing", "balanced", "balanced_draws", "augment",
                "precision", "compile", "channels_last", "seed", "init_seed", "data_seed",
                "log_every", "checkpoint_every", "tensorboard")
DATA_FIELDS = ("num_actions", "positives", "negatives", "near_solved", "near_sigma",
               "resolution", "frames", "seed")
EVAL_FIELDS = ("candidates", "lookahead")


def one_line_help(cls):
    """``cls`` with each field's docstring as its flag's help, on one line:
    tyro keeps a docstring's line breaks, which wrap the help where the
    source did. Applied under ``@dataclass``."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    hints = get_type_hints(cls, include_extras=True)
    for statement, following in zip(body, body[1:]):
        if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)):
            name = statement.target.id
            text = " ".join(following.value.value.split())
            cls.__annotations__[name] = Annotated[hints[name], tyro.conf.arg(help=text)]
    return cls


class Options:
    """What every command's options share: the counts that must be positive
    (``POSITIVE``), checked in one sentence before the command runs."""

    POSITIVE: ClassVar[tuple] = ()

    def check(self) -> None:
        for name in self.POSITIVE:
            value = getattr(self, name)
            if value is not None and value < 1:
                raise LfidError(f"--{name.replace('_', '-')} takes a positive integer, "
                                f"got {value}.")


@dataclass(kw_only=True)
@one_line_help
class PoolOptions(Options):
    workers: Optional[int] = None
    """simulator worker processes (default: all cores; with --ray: Ray actors, every CPU of
    the cluster)"""
    cache_dir: Optional[Path] = None
    """where status caches live (status/ in it) unless a command names its own; the lfid home
    is its parent (default: $LFID_HOME/cache)"""
    sim_venv: Optional[Path] = None
    """the simulator venv (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)"""

    POSITIVE: ClassVar[tuple] = ("workers",)


@dataclass(kw_only=True)
@one_line_help
class RayPoolOptions(PoolOptions):
    ray: Optional[str] = None
    """simulate on a Ray cluster: ADDRESS, or a bare --ray for $RAY_ADDRESS or a Ray of this
    machine (needs pip install 'lfid[ray]')"""


@dataclass(kw_only=True)
@one_line_help
class TaskOptions(RayPoolOptions):
    """The task selectors; each command adds its ``split`` (its choices and
    default differ)."""

    eval_setup: EvalSetup = "ball_within_template"
    """the eval setup whose fold is used"""
    fold: Fold = 0
    """the fold of the eval setup"""
    templates: Optional[str] = None
    """comma-separated templates to keep, e.g. 00000,00013"""
    task_ids: Optional[str] = None
    """comma-separated task ids (instead of a fold's split)"""
    tasks_per_template: Optional[int] = None
    """keep only the first N tasks of each template (CPU scale)"""

    POSITIVE: ClassVar[tuple] = ("workers", "tasks_per_template")


@dataclass(kw_only=True)
@one_line_help
class SetupOptions(Options):
    """create and verify the Python 3.9 simulator venv"""

    venv: Optional[Path] = None
    """where to create it (default: $LFID_SIM_VENV or $LFID_HOME/sim-venv)"""
    force: bool = False
    """rebuild even if it looks fine"""


@dataclass(kw_only=True)
@one_line_help
class ShowcaseOptions(PoolOptions):
    """simulate standard actions on a few tasks"""

    eval_setup: EvalSetup = "ball_within_template"
    """the eval setup whose test tasks are shown"""
    fold: Fold = 0
    """the fold"""
    tasks_per_template: int = 2
    """test tasks of each template"""
    actions: int = 200
    """the first N standard actions simulated per task"""

    POSITIVE: ClassVar[tuple] = ("workers", "tasks_per_template", "actions")


@dataclass(kw_only=True)
@one_line_help
class EvaluateCommand(TaskOptions):
    """AUCCESS of a scorer with the official protocol"""

    split: Literal["train", "dev", "test"] = "test"
    """which tasks of the fold"""
    scorer: str = "random"
    """a registered scorer (`lfid scorers` lists them, outside packages' too): random: PHYRE's
    RAND baseline as PHYRE ran it (the standard order, no seed); random-shuffled: a fresh order
    per task (--seed); mem: PHYRE's memorisation baseline, learned from train+dev for --split
    test, train for dev (needs a status cache of those tasks with --candidates actions)"""
    run: Optional[Path] = None
    """score with a trained model: a run folder from `lfid train`, a folder from `lfid export`,
    or hf:OWNER/NAME (a Hub repo in the local Hugging Face cache)"""
    status_cache: Optional[Path] = None
    """status cache root for mem (default: $LFID_HOME/cache/status)"""
    seed: int = 0
    """seed of random-shuffled"""
    online: Optional[float] = None
    """PHYRE's online agents, which learn from each test task's attempts in turn: with --run of
    a DQN, fine-tune N iterations after each task (DQN-O; PHYRE: 5 on cross); with --scorer mem,
    a test-simulation weight N (MEM-O; PHYRE: 10 ball cross, 1 two-ball cross)"""
    mirror: bool = False
    """with --run: score each candidate by the mean logit of its input and the input's
    left-right mirror (for models trained on mirrored scenes)"""
    channels_last: Optional[bool] = None
    """with --run: the model in channels-last memory order (faster CPU convolutions, scores
    equal to float rounding; default: as the run trained)"""
    shard: Optional[str] = None
    """i/N: evaluate every N-th task from i (default: RANK/WORLD_SIZE under torchrun, else
    all)"""
    out: Optional[Path] = None
    """output folder (default: $LFID_HOME/store/eval/SCORER-SETUP-HASH, where experiments find
    it)"""
    quiet: bool = False
    """no progress bars"""


@dataclass(kw_only=True)
@one_line_help
class CacheBuildOptions(TaskOptions):
    """statuses of the first N standard actions per task"""

    split: Literal["train", "dev", "test", "train+dev", "all"] = "train+dev"
    """which tasks of the fold (all: every one of the eval setup's tier, 2500 tasks)"""
    actions: int = 1000
    """N, the first standard actions per task (up to 100000)"""
    shard: Optional[str] = None
    """i/N: build every N-th task from i"""
    out: Optional[Path] = None
    """cache root (default: $LFID_HOME/cache/status)"""
    no_official: bool = False
    """simulate even where phyre's own 100k cache is on disk"""
    no_shipped: bool = False
    """simulate even the tasks whose statuses lfid ships (the cpu scale's train + dev tasks of
    within folds 0 and 1 and cross fold 0, 1,000 actions)"""
    quiet: bool = False
    """no progress bar"""

    POSITIVE: ClassVar[tuple] = ("workers", "tasks_per_template", "actions")


@dataclass(kw_only=True)
@one_line_help
class CacheInfoOptions(Options):
    """what a status cache holds, per template"""

    actions: int = 1000
    """the cache of the first N standard actions"""
    tier: Tier = "ball"
    """the action tier of the cache's tasks"""
    out: Optional[Path] = None
    """cache root (default: $LFID_HOME/cache/status)"""
    cache_dir: Optional[Path] = None
    """the cache folder whose status/ is the root (default: $LFID_HOME/cache)"""

    POSITIVE: ClassVar[tuple] = ("actions",)


@dataclass(kw_only=True)
@one_line_help
class DataBuildCommand(TaskOptions):
    """frames of chosen solved/unsolved actions per task"""

    data_preset: DataPreset = "cpu"
    """the data preset whose settings the flags below override (paper-lfi, paper-lfd: the
    paper's; rpin: RPIN's; cpu-lfi, cpu-lfd: the CPU miniature's)"""
    split: Literal["train", "dev", "test", "train+dev"] = "train"
    """which tasks of the fold"""
    status_cache: Optional[Path] = None
    """status cache root"""
    shard: Optional[str] = None
    """i/N: build every N-th task from i"""
    out: Optional[Path] = None
    """dataset folder (default: $LFID_HOME/store/data/SETUP-SPLIT-HASH, where experiments find
    it)"""
    samples: Optional[Path] = None
    """the sample store, shared by every dataset built into it (default: $LFID_HOME/store/samples,
    the experiments')"""
    quiet: bool = False
    """no progress bar"""


@dataclass(kw_only=True)
@one_line_help
class DataShowOptions(Options):
    """a PNG grid of samples"""

    dataset: Positional[Path]
    """a dataset folder (lfid data build)"""
    out: Optional[Path] = None
    """PNG path (default DATASET/samples.png)"""
    rows: int = 8
    """rows of samples, half solved, half not"""
    seed: int = 0
    """which samples are drawn"""

    POSITIVE: ClassVar[tuple] = ("rows",)


@dataclass(kw_only=True)
@one_line_help
class TrainCommand(Options):
    """train a model (one loop for every model)"""

    train_data: Path
    """the training dataset folder (lfid data build)"""
    model: str = "vit"
    """vit, swin, beit, pixel-resnet, timm:<any timm model name> (LfI); timesformer,
    video-resnet (GD, with --input clip); predrnn, ad (AD; --classifier video-resnet for the
    video CNN); dqn (PHYRE's DQN, with --input scene); `lfid models` lists every family"""
    recipe: Recipe = "cpu"
    """the training recipe whose settings the flags below override (paper: Adam 1e-4 -> 1e-6,
    10 epochs, batch 128; cpu: the CPU miniature's)"""
    model_size: Optional[ModelSize] = None
    """the model's size: paper (the base models at 224 px) or cpu (tiny, 64 px); default: the
    recipe's name"""
    pretrained: Optional[str] = None
    """hub, none, or a local weights file or folder; for --model ad: a predrnn run to start the
    predictor from"""
    freeze_predictor: bool = False
    """--model ad: keep the pretrained predictor fixed (serial schedule)"""
    alpha: float = 1.0
    """--model ad: weight of the dynamics loss (parallel schedule)"""
    beta: float = 1.0
    """--model ad: weight of the BCE loss (parallel schedule)"""
    classifier: Optional[VideoClassifier] = None
    """--model ad: the video classifier on the predicted clip (default timesformer, the
    paper's)"""
    loader_workers: int = 0
    """DataLoader processes that read the batches (0: one background thread); the batches do
    not depend on it"""
    resume: Literal["auto", "never"] = "auto"
    """auto: continue from the run's checkpoint if it has one; never: refuse a folder that holds
    one"""
    out: Optional[Path] = None
    """run folder (default: $LFID_HOME/store/runs/MODEL-SETUP-HASH, where experiments find it)"""
    quiet: bool = False
    """no progress bar"""

    def check(self) -> None:
        super().check()
        if self.loader_workers < 0:
            raise LfidError(f"--loader-workers takes 0 or more, got {self.loader_workers}.")


@dataclass(kw_only=True)
@one_line_help
class DemoOptions(Options):
    """the CPU demo: cache, data, LfI and GD, evaluation, report"""

    home: Optional[Path] = None
    """where the store and experiments live (default $LFID_HOME)"""
    families: Optional[Families] = None
    """the model families trained for the ViT and TimeSformer cells: cnn (the pixel ResNet and
    the video CNN) or transformers (the models as named); default the scale's"""
    dry_run: bool = False
    """check the demo's configuration and list what would run"""
    workers: Optional[int] = None
    """simulator worker processes (default: all cores)"""
    train_processes: Optional[int] = None
    """train the cells side by side in N processes, on cores / N threads each (default: 2
    where there are 2 cores or more)"""
    cache_dir: Optional[Path] = None
    """where status caches live (default: $LFID_HOME/cache)"""

    POSITIVE: ClassVar[tuple] = ("workers", "train_processes")


@dataclass(kw_only=True)
@one_line_help
class ExperimentCommand(RayPoolOptions):
    """run an experiment file: cache, data, train, evaluate per cell; report"""

    experiment: Positional[str]
    """a YAML file, or a name in configs/experiments (exp1 .. exp5, demo, tiers, action-input,
    tune-cpu, tune-resnets, tune-video, tune-video-levers, check-fold1, mini32)"""
    scale: Scale = "cpu"
    """the scale: cpu (the CPU miniature: tiny models, a task subset) or paper (the paper's
    models, data and folds)"""
    setups: Optional[str] = None
    """comma-separated: within, cross, 2b-within, 2b-cross (default: the file's)"""
    folds: Optional[str] = None
    """comma-separated folds, e.g. 0,1,2 (default: all ten at --scale paper, the file's at
    cpu)"""
    cells: Optional[str] = None
    """comma-separated cell ids to run, e.g. predrnn,ad-serial (a seeded cell's id runs its
    seeds; serial AD brings its predictor); the record keeps the other cells' rows (default:
    every cell)"""
    pretrained: Repeated[tuple[str, ...]] = ()
    """FAMILY=SOURCE: weights for every cell of a model family: hub, none, or a local file or
    folder, e.g. vit=/weights/vit.safetensors or timesformer=/weights/k600 (AD cells take their
    classifier's, timesformer's unless the cell names another); repeat per family"""
    compile: bool = False
    """torch.compile every trained cell"""
    gpus_per_cell: Optional[int] = None
    """with --ray or --slurm: GPUs each training cell asks for (DDP over them); default the
    scale's: 1 at paper, 0 at cpu"""
    slurm: Optional[str] = None
    """train the cells as Slurm jobs through submitit (needs pip install 'lfid[slurm]'): on
    PARTITION, or a bare --slurm for the cluster's default; the home must be on a file system
    every node sees"""
    slurm_account: Optional[str] = None
    """with --slurm: the account"""
    train_processes: Optional[int] = None
    """train the cells side by side in N processes of this machine, on cores / N threads each
    (default 1: one after the other on every core)"""
    options: Optional[Path] = None
    """a YAML file of the run's options (ExperimentOptions fields: setups, folds, cells,
    holdout, dry_run, progress, pretrained, compile, ray, slurm, gpus_per_cell, train_processes); a
    flag given goes over the file's value"""
    home: Optional[Path] = None
    """where the store and experiments live (default $LFID_HOME)"""
    dry_run: bool = False
    """validate the file and list the stages that would run"""
    families: Optional[Families] = None
    """the model families trained for the ViT and TimeSformer cells: cnn (the pixel ResNet and
    the video CNN) or transformers (the models as named); default the scale's; the record goes
    to <name>-<scale>-<families> where models are replaced"""
    tune: bool = False
    """tune a recipe without touching the test tasks: train on the fold's train split, test on
    its dev split; the record goes to <name>-<scale>-dev"""
    quiet: bool = False
    """no progress bars"""

    POSITIVE: ClassVar[tuple] = ("workers", "train_processes")

    def check(self) -> None:
        super().check()
        if self.gpus_per_cell is not None and self.gpus_per_cell < 0:
            raise LfidError(f"--gpus-per-cell takes 0 or more, got {self.gpus_per_cell}.")


@dataclass(kw_only=True)
@one_line_help
class ReportOptions(Options):
    """Markdown + PNG report from stored experiment records"""

    records: Positional[tuple[Path, ...]] = ()
    """record.json files or their folders (default: every experiment under $LFID_HOME)"""
    home: Optional[Path] = None
    """whose experiments/ to report (default $LFID_HOME)"""
    out: Optional[Path] = None
    """Markdown path (default $LFID_HOME/experiments/report.md)"""


@dataclass(kw_only=True)
@one_line_help
class HeatmapOptions(TaskOptions):
    """P(success | action) maps: truth beside a model"""

    split: Literal["train", "dev", "test", "train+dev", "all"] = "test"
    """which tasks of the fold (all: every one of the eval setup's tier, 2500 tasks)"""
    run: Optional[Path] = None
    """a run whose predicted map to show (an LfI or AD model): a run folder, an exported folder
    or hf:OWNER/NAME"""
    actions: int = 10_000
    """the first N standard actions"""
    threshold: float = 0.8
    """show actions the model rates above this likelihood"""
    out: Optional[Path] = None
    """PNG path"""

    POSITIVE: ClassVar[tuple] = ("workers", "tasks_per_template", "actions")


@dataclass(kw_only=True)
@one_line_help
class StripOptions(Options):
    """PNG of predicted vs true frames of a predrnn/ad run"""

    run: Positional[Path]
    """a predrnn or ad run folder"""
    dataset: Positional[Path]
    """a dataset with at least 4 frames"""
    out: Optional[Path] = None
    """PNG path (default RUN/predictions.png)"""
    rows: int = 4
    """samples shown, one a row"""
    seed: int = 0
    """which samples are drawn"""

    POSITIVE: ClassVar[tuple] = ("rows",)


@dataclass(kw_only=True)
@one_line_help
class ExportOptions(Options):
    """write a run as a self-contained Hugging Face model folder (safetensors)"""

    run: Positional[Path]
    """a run folder from `lfid train` or `lfid experiment`"""
    out: Positional[Path]
    """the folder to write: a new or empty folder, or an earlier export with --overwrite"""
    overwrite: bool = False
    """replace an earlier lfid export at OUT (atomically; a folder with other files is never
    replaced)"""
    push: Optional[str] = None
    """OWNER/NAME: then upload the folder to this Hub model repo (created if missing; log in
    first with `hf auth login`)"""
    private: bool = False
    """with --push: a private repo"""
    evaluations: tuple[Path, ...] = ()
    """evaluation folders of the run to include (default: every evaluation of it in its
    store)"""


@dataclass(kw_only=True)
@one_line_help
class ArchiveOptions(Options):
    """copy an experiment's record with its per-task results and heat maps to a folder of its
    own (a few KiB per evaluation, to keep or commit)"""

    record: Positional[Path]
    """a record.json of `lfid experiment`, or its folder ($LFID_HOME/experiments/NAME/)"""
    out: Positional[Path]
    """the folder to write (its archive is replaced)"""


@dataclass(kw_only=True)
@one_line_help
class ModelsOptions(Options):
    """every model family lfid knows, its input and where it came from"""


@dataclass(kw_only=True)
@one_line_help
class ScorersOptions(Options):
    """every registered scorer (agent), what it needs and where it came from"""


@dataclass(kw_only=True)
@one_line_help
class CompareOptions(Options):
    """AUCCESS of A minus B with a 95 % interval over seeds and test tasks"""

    evaluations: Positional[tuple[Path, ...]]
    """side A: evaluation folders (or results.json), one per seed and fold, or RECORD:CELL
    (every seed of an experiment record's cell; RECORD a record.json or its folder, e.g.
    .lfid/experiments/demo-cpu-cnn/record.json:vit)"""
    against: tuple[Path, ...]
    """side B: evaluation folders of the same tasks, or RECORD:CELL"""
    name: Optional[str] = None
    """side A's name in the verdict"""
    against_name: Optional[str] = None
    """side B's name in the verdict"""
    pair_seeds: bool = False
    """seed i of A and seed i of B belong together (the same data order or initial weights: a
    lever against its baseline)"""
    clustered: bool = False
    """templates, not tasks, are the sampled unit: the interval is about new templates"""
    setup: Optional[SetupName] = None
    """only the evaluations of this eval setup on both sides (within, cross, 2b-within,
    2b-cross or phyre's names), e.g. one column of a record that ran several"""
    fold: Optional[Fold] = None
    """only the evaluations of this fold on both sides"""
    borrow_seed_variance: tuple[str, ...] = ()
    """RECORD:CELL: multi-seed cells (of the same model family) whose pooled seed variance a
    one-seed side borrows (at least 4 degrees of freedom); without it a one-seed side's interval
    covers tasks only"""


@dataclass(kw_only=True)
@one_line_help
class MergeOptions(Options):
    """join sharded evaluations into one results.json"""

    out: Positional[Path]
    """folder for the merged results.json"""
    shards: Positional[tuple[Path, ...]]
    """the shards' results.json files"""


# ---- the fields that come from the configs --------------------------------

_ENTRY = re.compile(r"^\s{4}([a-z_]+(?:, [a-z_]+)*): (.*)$")


def field_docs(cls) -> dict:
    """{field name: its help text} from the ``name: text`` entries of the
    class docstring (continuation lines indented further)."""
    docs, current = {}, None
    for line in (cls.__doc__ or "").splitlines():
        match = _ENTRY.match(line)
        if match:
            current = match.group(1).split(", ")
            for name in current:
                docs[name] = match.group(2).strip()
        elif current and line.startswith(" " * 8) and line.strip():
            for name in current:
                docs[name] += " " + line.strip()
        else:
            current = None
    return docs


# Where a flag takes more than the field's type says, or is spelled otherwise.
_FLAG_TYPES = {"grad_clip": Union[float, Literal["none"]], "dev_data": Path, "test_data": Path,
               "input": Literal[INPUTS], "precision": Literal[PRECISIONS]}
_FLAG_NAMES = {"num_actions": "actions"}


def config_fields(cls, names: tuple, default_is: str) -> list:
    """make_dataclass entries for the fields ``names`` of the config ``cls``:
    each Optional with None ("``default_is``"), its help from the class
    docstring. A field without a docstring entry cannot be a flag."""
    hints, docs = get_type_hints(cls), field_docs(cls)
    entries = []
    for name in names:
        if name not in docs:
            raise TypeError(f"{cls.__name__}.{name} has no entry in the class docstring, so it "
                            f"has no help text for its flag")
        kind = _FLAG_TYPES.get(name) or _plain(hints[name])
        flag = _FLAG_NAMES.get(name, name)
        # The hint in place of tyro's "(default: None)": None means the preset's value.
        arg = tyro.conf.arg(help=docs[name].rstrip("."),
                            help_behavior_hint=f"(default: {default_is})")
        entries.append((flag, Annotated[Optional[kind], arg], field(default=None)))
    return entries


def _plain(annotation):
    """int from Optional[int] (the flag is Optional either way)."""
    inner = [a for a in getattr(annotation, "__args__", ()) if a is not type(None)]
    return inner[0] if getattr(annotation, "__origin__", None) is Union and len(inner) == 1 \
        else annotation


TrainOptions = make_dataclass("TrainOptions", config_fields(TrainConfig, TRAIN_FIELDS,
                                                            "the recipe's"),
                              bases=(TrainCommand,), kw_only=True)
TrainOptions.__doc__ = TrainCommand.__doc__
DataBuildOptions = make_dataclass("DataBuildOptions", config_fields(DataConfig, DATA_FIELDS,
                                                                    "the data preset's"),
                                  bases=(DataBuildCommand,), kw_only=True)
DataBuildOptions.__doc__ = DataBuildCommand.__doc__
DataBuildOptions.POSITIVE = TaskOptions.POSITIVE + ("actions",)
EvaluateOptions = make_dataclass("EvaluateOptions", config_fields(EvalConfig, EVAL_FIELDS,
                                                                  "PHYRE's protocol"),
                                 bases=(EvaluateCommand,), kw_only=True)
EvaluateOptions.__doc__ = EvaluateCommand.__doc__


def flag_values(options, names: tuple) -> dict:
    """{config field: value} of the config flags among ``names`` that were given."""
    values = {}
    for name in names:
        value = getattr(options, _FLAG_NAMES.get(name, name), None)
        if value is not None:
            values[name] = value
    return values


def option_names(cls) -> list:
    return [f.name for f in fields(cls)]
