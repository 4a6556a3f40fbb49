"""Sample datasets: for each task, a seeded choice of solved and unsolved
actions from the status cache, with their frames, in a store keyed by task.

For every chosen action the store keeps the first frame (red ball drawn in)
and, when ``frames > 1``, the ground-truth rollout at 1 s intervals, padded
with its last frame (as the paper does), all downsampled to ``resolution``
with ``lfid.sim.frames.downsample``, as uint8 colour indices compressed
exactly by ``lfid.data.codec``. With ``frames = 0`` (a *scene* dataset, for
models that take the action as numbers: PHYRE's DQN) it keeps no frame at
all: the task's initial scene, without the ball, is its reference frame, and
each sample is its action and label.

A task's samples depend only on the task and the *sampling* part of the
config (actions, positives, negatives, resolution, frames, seed,
degradation), not on the eval setup, fold or split that lists it. So each
task is built once into the sample store, and a dataset is a list of tasks
over it: a second setup, fold or experiment reuses every task already built.

The layout is in ``lfid.data.layout``.

A build that is interrupted leaves only complete tasks; run again, it builds
the missing ones. Builders claim each task with a lock (``<sampling key>/.locks``,
``lfid.locks``), so several of them on one store, of one dataset or of
datasets that share tasks, build each task once and never touch a temporary
folder that a live builder owns. ``shard=(i, N)`` builds every N-th task from
i, so N processes (or machines on one file system) build side by side;
whichever finishes last (or a later plain run) writes the manifest.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import zlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from lfid.progress import progress_bar

from lfid.data.cache import StatusCache
from lfid.errors import LfidError
from lfid.files import check_free_space, read_json, sha256_file, write_json_atomic
from lfid.locks import claim, claim_each
from lfid.data.layout import FORMAT, TASK_FILES, task_folder
from lfid.sim.clips import rollout_clips
from lfid.sim.simulator import Simulator
from lfid.sim.protocol import UNKNOWN_STATUS
from lfid.tasks import check_eval_setup, group_by_template, split_tasks
from lfid.version import code_version

# What a task's samples depend on; eval setup, fold, split and the task
# selection only choose which tasks a dataset lists.
SAMPLING_FIELDS = ("num_actions", "positives", "negatives", "resolution", "frames", "seed",
                   "degradation", "near_solved", "near_sigma")
# Fields stored (and hashed) only where they differ from these defaults, so
# datasets built before a field existed keep their names.
OPTIONAL_FIELDS = {"degradation": None, "near_solved": 0, "near_sigma": 0.05}
SPLITS = ("train", "dev", "test", "train+dev")


@dataclass(frozen=True)
class DataConfig:
    """What a sample dataset holds. Validated on creation.

    eval_setup, fold, split: the fold's split whose tasks the dataset lists.
    tasks: a subset of the split (CPU scale); None = the whole split.
    num_actions: choose among the first N standard actions (the status cache's N).
    positives, negatives: at most this many solved / unsolved valid actions
        per task, chosen among the first ``num_actions`` standard actions.
    resolution: pixels per side of the stored frames.
    frames: frames per sample at 1 s intervals (1 = first frame only; 0 = none,
        the task's initial scene without the ball stored once per task).
    seed: seeds the choice of actions and the near-solved draws.
    degradation: exp5's controlled error of the clips (``lfid.degrade``).
    near_solved: extra samples per task drawn near its solved actions (a
        solved standard action plus Gaussian noise of std ``near_sigma`` on
        x, y and radius, clipped to [0, 1]), each simulated for its true
        label; invalid draws are dropped. Solving regions are contiguous, so
        a third to two fifths of them solve: many more positives, and hard negatives
        at the region's edge, for a few simulations each where the status
        cache paid ~100 per solved action (PHYRE-B's random solve rate is
        about 1 %). Tasks without a solved action get none.
    near_sigma: the std of the near-solved draws, in action units.
    """

    eval_setup: str = "ball_within_template"
    fold: int = 0
    split: str = "train"
    tasks: Optional[tuple] = None
    num_actions: int = 1000
    positives: int = 20
    negatives: int = 20
    resolution: int = 64
    frames: int = 8
    seed: int = 0
    degradation: Optional[dict] = None
    near_solved: int = 0
    near_sigma: float = 0.05

    def __post_init__(self):
        check_eval_setup(self.eval_setup, self.fold)
        if self.split not in SPLITS:
            raise LfidError(f"Unknown split {self.split!r}; choose one of {', '.join(SPLITS)}.")
        for name, low, high in (("num_actions", 1, 100_000), ("positives", 0, 100_000),
                                ("negatives", 0, 100_000), ("resolution", 8, 256),
                                ("frames", 0, 17), ("near_solved", 0, 100_000)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise LfidError(f"{name} must be an integer from {low} to {high}, got {value!r}.")
        if not (isinstance(self.near_sigma, (int, float)) and 0 < self.near_sigma <= 1):
            raise LfidError(f"near_sigma must be a number in (0, 1], got {self.near_sigma!r}.")
        if self.positives + self.negatives == 0:
            raise LfidError("positives and negatives are both 0: the dataset would be empty.")
        if self.degradation is not None:
            from lfid.degrade import Degradation

            Degradation(**self.degradation)  # validates it
            if self.frames < 2:
                raise LfidError("A degradation acts on frames 1 and later; it needs frames >= 2.")

    def to_json(self) -> dict:
        """The config as stored and hashed; the ``OPTIONAL_FIELDS`` only
        where set, so datasets built before they existed keep their names."""
        data = json.loads(json.dumps(asdict(self)))
        if data["near_solved"] == 0:
            data["near_sigma"] = OPTIONAL_FIELDS["near_sigma"]  # meaningless without near samples
        return {k: v for k, v in data.items()
                if k not in OPTIONAL_FIELDS or v != OPTIONAL_FIELDS[k]}


# Presets: the paper's LfI data (authors' code: up to 1000 + 1000 per task from
# the 100k cache, 224 px), its GD/AD data (100 + 100, 8 frames), RPIN's
# 100 + 400 at 128 px, the small ``cpu`` set (20 + 20, 8 frames), and the
# CPU miniature's two (the ``cpu`` scale; tuned on train against dev tasks,
# docs/cpu-miniature.md). cpu-lfi keeps every valid action of the 1,000 the
# status cache simulated (first frames are one render each, ~200 B stored)
# and 100 near-solved draws: about 40 solved and 750 unsolved per task. Its
# ViT reached 26.4 AUCCESS on 50 dev tasks where 20 + 20 gave 21.3. cpu-lfd keeps every
# solved action, 50 unsolved and 60 near-solved draws, about 100 rollouts per
# task. The scene presets are PHYRE's DQN data: every valid action of the
# status cache (its 100k at the paper scale, as neural_agent.train takes the
# whole cache) with its label, and each task's initial scene at 256 px, the
# size PHYRE's DQN reads (``simulator.initial_scenes``); at the cpu scale the
# same at 64 px.
PRESETS = {
    "paper-lfi": DataConfig(num_actions=100_000, positives=1000, negatives=1000, resolution=224,
                            frames=1),
    "paper-lfd": DataConfig(num_actions=100_000, positives=100, negatives=100, resolution=224,
                            frames=8),
    "rpin": DataConfig(num_actions=100_000, positives=100, negatives=400, resolution=128, frames=8),
    "cpu": DataConfig(num_actions=1000, positives=20, negatives=20, resolution=64, frames=8),
    "cpu-lfi": DataConfig(num_actions=1000, positives=1000, negatives=1000, resolution=64,
                          frames=1, near_solved=100, near_sigma=0.02),
    "cpu-lfd": DataConfig(num_actions=1000, positives=1000, negatives=50, resolution=64,
                          frames=8, near_solved=60, near_sigma=0.02),
    "paper-dqn": DataConfig(num_actions=100_000, positives=100_000, negatives=100_000,
                            resolution=256, frames=0),
    "cpu-scene": DataConfig(num_actions=1000, positives=1000, negatives=1000, resolution=64,
                            frames=0),
}


def preset(name: str, **overrides) -> DataConfig:
    if name not in PRESETS:
        raise LfidError(f"Unknown data preset {name!r}; choose one of {', '.join(PRESETS)}.")
    return replace(PRESETS[name], **overrides)


def choose_actions(statuses: np.ndarray, config: DataConfig, task_id: str) -> np.ndarray:
    """Sorted indices of the chosen actions of one task: up to P solved and Q
    unsolved valid ones, drawn with a generator seeded by (seed, task)."""
    rng = np.random.default_rng([config.seed, zlib.crc32(task_id.encode())])
    chosen = []
    for label, limit in ((1, config.positives), (-1, config.negatives)):
        pool = np.flatnonzero(statuses == label)
        chosen.append(rng.choice(pool, size=min(limit, len(pool)), replace=False))
    return np.sort(np.concatenate(chosen)).astype(np.int64)


def sampling_config(config: DataConfig) -> dict:
    """The part of the config a task's samples depend on (JSON-able)."""
    data = config.to_json()
    return {key: data[key] for key in SAMPLING_FIELDS if key in data}


def sampling_key(config: DataConfig) -> str:
    """The store folder of a sampling config: readable, then a hash."""
    payload = json.dumps({"format": FORMAT, **sampling_config(config)}, sort_keys=True)
    digest = hashlib.sha256(payload.encode()).hexdigest()[:10]
    near = f"-near{config.near_solved}" if config.near_solved else ""
    return (f"a{config.num_actions}-p{config.positives}n{config.negatives}{near}"
            f"-r{config.resolution}-f{config.frames}-s{config.seed}-{digest}")


def build_dataset(config: DataConfig, out_dir: Path, status_cache: StatusCache,
                  pool: Simulator, shard: tuple = (0, 1),
                  progress: bool = True, samples_root: Optional[Path] = None,
                  log: Callable[[str], None] = print) -> Optional[dict]:
    """Build this process's missing tasks into the sample store; returns the
    manifest once every task of the dataset is there.

    Several builders may share one store at once (``lfid.locks``): each task
    is built by one of them, the others wait for it or find it done.
    log: where a line saying what this builder waits for goes.

    samples_root: the sample store (experiments share ``<store>/samples``);
        default ``out_dir/samples``, a dataset that holds its own samples.
    """
    if status_cache.num_actions != config.num_actions:
        raise LfidError(f"The status cache holds {status_cache.num_actions} actions per task but "
                        f"the data config wants {config.num_actions}; build a matching cache.")
    tasks = split_tasks(config.eval_setup, config.fold, config.split, config.tasks)
    missing = status_cache.missing(tasks)
    if missing:
        raise LfidError(f"{len(missing)} of the {len(tasks)} tasks (first: {missing[0]}) are not "
                        f"in the status cache at {status_cache.folder}; build them first with "
                        f"`lfid cache build` and the same task selection.")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _claim(out_dir / "config.json", config.to_json(), f"{out_dir} holds a dataset built with "
           f"another config", "choose another --out or delete it")
    store = Path(samples_root if samples_root is not None else out_dir / "samples") \
        / sampling_key(config)
    store.mkdir(parents=True, exist_ok=True)
    _claim(store / "config.json", sampling_config(config), f"{store} holds samples of another "
           f"config", "delete it")

    index, count = shard
    built = lambda t: (task_folder(store, t) / "meta.json").exists()  # noqa: E731
    todo = [t for t in tasks[index::count] if not built(t)]
    chosen = {t: choose_actions(status_cache.statuses(t), config, t) for t in todo}
    per_sample = config.frames * config.resolution ** 2  # raw: a bound until a task is built
    # Each task is claimed before it is built (lfid.locks): another builder
    # of the same store, of this dataset or of another that lists the task,
    # builds the tasks it holds while this one builds the rest.
    claims = claim_each(todo, lambda t: task_folder(store, t), built,
                        lambda t: f"the samples of {t} in {store.name}", log)
    with progress_bar(total=len(todo), unit="task", disable=not progress,
                      desc=f"dataset {out_dir.name}") as bar:
        position = 0
        for (task_id,) in claims:
            if position < 2:
                # Check the disk first: before the first task for its raw
                # bytes, then for the rest at 1.5x the bytes per sample the
                # first one took (the codec's ratio depends on the scenes).
                left = [task_id] if position == 0 else [t for t in todo if not built(t)]
                check_free_space(store, int(sum(len(chosen[t]) for t in left) * per_sample),
                                 f"The dataset {out_dir.name} ({len(left)} missing "
                                 f"task{'s' if len(left) != 1 else ''} of its sample store)")
            meta = _build_task(config, store, task_id, chosen[task_id], status_cache, pool)
            if position == 0 and meta["samples"]:
                per_sample = 1.5 * meta["stored_bytes"] / meta["samples"]
            position += 1
            bar.update()
        bar.update(len(todo) - bar.n)  # the tasks another builder built
    if not all(built(t) for t in tasks):
        return None  # other shards' tasks are still to come
    manifest = out_dir / "manifest.json"

    def written() -> bool:
        stored = read_json(manifest)
        return stored is not None and stored["tasks"] == tasks and \
            stored["config"] == config.to_json()

    with claim(manifest, f"the manifest of {out_dir.name}", written, log) as mine:
        return _write_manifest(config, out_dir, store, tasks) if mine else read_json(manifest)


def _claim(path: Path, wanted: dict, conflict: str, fix: str) -> None:
    """Write ``wanted`` to ``path``, or check that it holds it already."""
    stored = read_json(path)
    if stored is None:
        write_json_atomic(path, wanted, indent=1)
    elif stored != wanted:
        changed = sorted(k for k in set(wanted) | set(stored) if stored.get(k) != wanted.get(k))
        raise LfidError(f"{conflict} (differs in {', '.join(changed)}); {fix}.")


def _build_task(config: DataConfig, store: Path, task_id: str, chosen: np.ndarray,
                status_cache: StatusCache, pool: Simulator) -> dict:
    """Simulate, encode and write one task's samples; returns its meta."""
    from lfid.data import codec

    all_statuses = status_cache.statuses(task_id)
    statuses = all_statuses[chosen]
    standard = status_cache.actions()  # the task's tier's list: 3 or 6 numbers an action
    actions = standard[chosen]
    frames = _frames_of(pool, task_id, actions, chosen, statuses, config)
    if config.frames == 0 and len(chosen):  # the cache's statuses are the labels: check a few
        _check_statuses(pool, task_id, actions[:CHECKED_SCENE_SAMPLES],
                        statuses[:CHECKED_SCENE_SAMPLES])
    if config.near_solved:
        near_actions, near_statuses, near_frames = _near_solved_samples(
            config, pool, task_id, standard[all_statuses == 1])
        chosen = np.concatenate([chosen, np.full(len(near_actions), -1, np.int64)])
        statuses = np.concatenate([statuses, near_statuses])
        actions = np.concatenate([actions, near_actions])
        frames = np.concatenate([frames, near_frames])
    size = config.resolution
    if config.frames == 0:  # a scene dataset: the scene is all there is to store
        from lfid.sim.frames import downsample

        reference = downsample(pool.initial_scenes([task_id])[0], size)
        blobs = [b""] * len(frames)
    else:
        reference = frames[0, 0] if len(frames) else np.zeros((size, size), np.uint8)
        blobs = [codec.encode(f, reference) for f in frames]
    arrays = {"offsets.npy": np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).astype(np.int64),
              "labels.npy": (statuses == 1).astype(np.uint8),
              "actions.npy": actions.astype(np.float32),
              "action_index.npy": chosen.astype(np.int32)}  # -1: a near-solved draw
    folder = task_folder(store, task_id)
    # This builder holds the task's lock, so any temporary folder of it is
    # what a killed builder left: no live writer owns one.
    for stale in store.glob(f"{folder.name}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}")
    tmp.mkdir()
    for name, array in arrays.items():
        np.save(tmp / name, array)
    (tmp / "frames.bin").write_bytes(b"".join(blobs))
    (tmp / "reference.bin").write_bytes(codec.encode_reference(reference))
    stored = sum((tmp / name).stat().st_size for name in TASK_FILES)
    meta = {"task": task_id, "samples": int(len(chosen)),
            "positives": int((statuses == 1).sum()), "negatives": int((statuses == -1).sum()),
            "raw_bytes": int(frames.nbytes), "stored_bytes": int(stored),
            "sha256": {name: sha256_file(tmp / name) for name in TASK_FILES}}
    write_json_atomic(tmp / "meta.json", meta, indent=1)
    os.replace(tmp, folder)
    return meta


def _near_solved_samples(config: DataConfig, pool: Simulator, task_id: str,
                         solved: np.ndarray) -> tuple:
    """(float32 (n, D) actions, int8 (n,) statuses, uint8 (n, frames, R, R))
    of the task's valid near-solved draws (``DataConfig.near_solved``) around
    its solved standard actions ``solved`` (m, D; D = 3 or 6 for two balls),
    from a generator seeded by (seed, task) apart from ``choose_actions``'."""
    size = config.resolution
    if len(solved) == 0:
        return (np.zeros((0, solved.shape[1]), np.float32), np.zeros(0, np.int8),
                np.zeros((0, config.frames, size, size), np.uint8))
    rng = np.random.default_rng([config.seed, zlib.crc32(task_id.encode()), 1])
    base = solved[rng.choice(len(solved), size=config.near_solved)]
    draws = np.clip(base + rng.normal(0.0, config.near_sigma, base.shape), 0.0, 1.0)
    draws = draws.astype(np.float32)
    task_ids = [task_id] * len(draws)
    if config.frames > 1 and config.degradation is None:  # the rollout gives the status too
        clips, statuses = rollout_clips(pool, task_ids, draws, config.frames, config.resolution)
        valid = statuses != 0
        return draws[valid], statuses[valid], clips[valid]
    statuses = np.asarray(pool.statuses(task_ids, draws), np.int8)
    valid = statuses != 0
    draws, statuses = draws[valid], statuses[valid]
    # Indices past the standard list: exp5's per-sample degradation seeds.
    pseudo = config.num_actions + np.flatnonzero(valid)
    return draws, statuses, _frames_of(pool, task_id, draws, pseudo, statuses, config)


def _frames_of(pool: Simulator, task_id: str, actions: np.ndarray, chosen: np.ndarray,
               statuses: np.ndarray, config: DataConfig) -> np.ndarray:
    """uint8 (n, frames, R, R) for one task's chosen actions, checked against
    the cache's statuses (a mismatch means a corrupt cache)."""
    task_ids = [task_id] * len(actions)
    if len(actions) == 0 or config.frames == 0:
        return np.zeros((len(actions), config.frames, config.resolution, config.resolution),
                        np.uint8)
    if config.degradation is not None:  # exp5: the clips of a dynamics model with a set error
        from lfid.degrade import Degradation, degraded_clips
        from lfid.sim.protocol import UNKNOWN_STATUS as UNKNOWN

        clips = degraded_clips(pool, Degradation(**config.degradation), task_ids, actions,
                               chosen, config.frames, config.resolution)
        if not np.all((clips.known == UNKNOWN) | (clips.known == statuses)):
            raise LfidError(f"The simulator disagrees with the status cache on {task_id}; "
                            f"rebuild the cache.")
        return clips.frames
    if config.frames == 1:
        first = pool.first_frames(task_ids, actions, resolution=config.resolution)
        if not first.valid.all():
            raise LfidError(f"The status cache calls an invalid action of {task_id} valid; "
                            f"rebuild the cache.")
        return first.frames[:, None]
    # The labels are the cache's: only the steps of the stored frames are
    # simulated, and the statuses they tell are checked against it.
    clips, simulated = rollout_clips(pool, task_ids, actions, config.frames, config.resolution,
                                     truncate=True)
    told = simulated != UNKNOWN_STATUS
    if not np.array_equal(simulated[told], statuses[told]):
        raise LfidError(f"The simulator disagrees with the status cache on {task_id}; "
                        f"rebuild the cache.")
    return clips


# A scene dataset simulates nothing for its labels (the status cache's), so
# the first actions of each task are simulated again as a check of the cache.
CHECKED_SCENE_SAMPLES = 16


def _check_statuses(pool: Simulator, task_id: str, actions: np.ndarray,
                    statuses: np.ndarray) -> None:
    simulated = np.asarray(pool.statuses([task_id] * len(actions), actions), np.int8)
    if not np.array_equal(simulated, statuses):
        raise LfidError(f"The simulator disagrees with the status cache on {task_id}; "
                        f"rebuild the cache.")


def _write_manifest(config: DataConfig, out_dir: Path, store: Path, tasks: list) -> dict:
    counts, metas, per_template = {}, {}, {}
    raw = stored = 0
    for task_id in tasks:
        path = task_folder(store, task_id) / "meta.json"
        meta = read_json(path)
        if meta is None:
            raise LfidError(f"{path} is unreadable; delete {path.parent} and build again.")
        counts[task_id] = {"positives": meta["positives"], "negatives": meta["negatives"]}
        metas[task_id] = sha256_file(path)
        raw, stored = raw + meta["raw_bytes"], stored + meta["stored_bytes"]
    for template, ids in group_by_template(tasks).items():
        rows = [counts[t] for t in ids]
        per_template[template] = {
            "tasks": len(ids), "positives": sum(r["positives"] for r in rows),
            "negatives": sum(r["negatives"] for r in rows),
            "tasks_without_positives": sum(r["positives"] == 0 for r in rows)}
    positives = sum(v["positives"] for v in per_template.values())
    negatives = sum(v["negatives"] for v in per_template.values())
    manifest = {"format": FORMAT, "config": config.to_json(),
                "samples_dir": os.path.relpath(store, out_dir), "tasks": tasks,
                "task_meta_sha256": metas, "counts": counts, "per_template": per_template,
                "samples": positives + negatives, "positives": positives, "negatives": negatives,
                "raw_bytes": raw, "stored_bytes": stored,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code_version": code_version()}
    write_json_atomic(out_dir / "manifest.json", manifest, indent=1)
    return manifest


def balance_table(manifest: dict) -> str:
    """Class balance per template, since hard templates have few positives."""
    lines = [f"{manifest['samples']} samples: {manifest['positives']} solved, "
             f"{manifest['negatives']} unsolved, {len(manifest['tasks'])} tasks",
             f"{'template':>8} {'tasks':>5} {'solved':>7} {'unsolved':>9} {'tasks w/o solved':>17}"]
    for template, row in manifest["per_template"].items():
        lines.append(f"{template:>8} {row['tasks']:>5} {row['positives']:>7} {row['negatives']:>9} "
                     f"{row['tasks_without_positives']:>17}")
    return "\n".join(lines)
