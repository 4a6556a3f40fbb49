"""Sample datasets: for each task, a seeded choice of solved and unsolved
actions from the status cache, with their frames, in memory-mappable shards.

For every chosen action a shard stores the first frame (red ball drawn in)
and, when ``frames > 1``, the ground-truth rollout at 1 s intervals, padded
with its last frame (as the paper does), all downsampled to ``resolution``
with ``lfid.sim.frames.downsample`` and kept as uint8 colour indices.

Layout of a dataset folder::

    config.json                 the DataConfig it was built with
    shard-00000/                one folder per group of tasks, renamed into place when complete
        frames.npy              uint8 (S, T, R, R); frames[:, 0] is the first frame
        labels.npy              uint8 (S,), 1 = solved
        actions.npy             float32 (S, 3)
        action_index.npy        int32 (S,), index in the standard action list
        task_index.npy          int32 (S,), index into manifest["tasks"]
        meta.json               counts and the sha256 of every file above
    manifest.json               written last: tasks, per-task and per-template counts, shard hashes

A build that is interrupted leaves only complete shards; run again, it builds
the missing ones. ``shard=(i, N)`` builds shards k with k % N == i, so N
processes can build side by side; whichever finishes last (or a later plain
run) writes the manifest.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import zlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np
from lfid.progress import progress_bar

from lfid.data.cache import StatusCache
from lfid.errors import LfidError
from lfid.files import check_free_space, read_json, sha256_file, write_json_atomic
from lfid.sim.pool import SimulatorPool
from lfid.tasks import check_eval_setup, group_by_template, split_tasks
from lfid.version import code_version

FORMAT = 1
ARRAYS = ("frames", "labels", "actions", "action_index", "task_index")
SPLITS = ("train", "dev", "test", "train+dev")


@dataclass(frozen=True)
class DataConfig:
    """What a sample dataset holds. Validated on creation.

    positives, negatives: at most this many solved / unsolved valid actions
        per task, chosen among the first ``num_actions`` standard actions.
    frames: frames per sample at 1 s intervals (1 = first frame only).
    tasks: a subset of the split (CPU scale); None = the whole split.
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
    tasks_per_shard: int = 25
    degradation: Optional[dict] = None

    def __post_init__(self):
        check_eval_setup(self.eval_setup, self.fold)
        if self.split not in SPLITS:
            raise LfidError(f"Unknown split {self.split!r}; choose one of {', '.join(SPLITS)}.")
        for name, low, high in (("num_actions", 1, 100_000), ("positives", 0, 100_000),
                                ("negatives", 0, 100_000), ("resolution", 8, 256),
                                ("frames", 1, 17), ("tasks_per_shard", 1, 2500)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise LfidError(f"{name} must be an integer from {low} to {high}, got {value!r}.")
        if self.positives + self.negatives == 0:
            raise LfidError("positives and negatives are both 0: the dataset would be empty.")
        if self.degradation is not None:
            from lfid.degrade import Degradation

            Degradation(**self.degradation)  # validates it
            if self.frames < 2:
                raise LfidError("A degradation acts on frames 1 and later; it needs frames >= 2.")

    def to_json(self) -> dict:
        """The config as stored and hashed; ``degradation`` only where set,
        so datasets built before exp5 keep their names."""
        data = json.loads(json.dumps(asdict(self)))
        if data["degradation"] is None:
            del data["degradation"]
        return data


# Presets: the paper's LfI data (authors' code: up to 1000 + 1000 per task from
# the 100k cache, 224 px), its GD/AD data (100 + 100, 8 frames), RPIN's
# 100 + 400 at 128 px, and the CPU scale that tests and the demo use.
PRESETS = {
    "paper-lfi": DataConfig(num_actions=100_000, positives=1000, negatives=1000, resolution=224,
                            frames=1),
    "paper-lfd": DataConfig(num_actions=100_000, positives=100, negatives=100, resolution=224,
                            frames=8),
    "rpin": DataConfig(num_actions=100_000, positives=100, negatives=400, resolution=128, frames=8),
    "cpu": DataConfig(num_actions=1000, positives=20, negatives=20, resolution=64, frames=8),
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


def pad_rollout(frames: np.ndarray, length: int) -> np.ndarray:
    """(T, H, W) -> (length, H, W): the first ``length`` frames, the last one
    repeated where the rollout is shorter (a solved run stops early)."""
    if len(frames) == 0:
        raise ValueError("a valid action has at least one frame")
    if len(frames) >= length:
        return frames[:length]
    return np.concatenate([frames, np.repeat(frames[-1:], length - len(frames), axis=0)])


def _shard_name(k: int) -> str:
    return f"shard-{k:05d}"


def build_dataset(config: DataConfig, out_dir: Path, status_cache: StatusCache,
                  pool: SimulatorPool, cache_dir: Path, shard: tuple = (0, 1),
                  progress: bool = True) -> Optional[dict]:
    """Build this process's shards; returns the manifest once all shards exist."""
    if status_cache.num_actions != config.num_actions:
        raise LfidError(f"The status cache holds {status_cache.num_actions} actions per task but "
                        f"the data config wants {config.num_actions}; build a matching cache.")
    tasks = split_tasks(config.eval_setup, config.fold, config.split, config.tasks, cache_dir, pool)
    missing = status_cache.missing(tasks)
    if missing:
        raise LfidError(f"{len(missing)} of the {len(tasks)} tasks (first: {missing[0]}) are not "
                        f"in the status cache at {status_cache.folder}; build them first with "
                        f"`lfid cache build` and the same task selection.")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stored = read_json(out_dir / "config.json")
    wanted = config.to_json()
    if stored is None:
        write_json_atomic(out_dir / "config.json", wanted, indent=1)
    elif stored != wanted:
        changed = sorted(k for k in wanted if stored.get(k) != wanted[k])
        raise LfidError(f"{out_dir} holds a dataset built with another config (differs in "
                        f"{', '.join(changed)}); choose another --out or delete it.")

    groups = [tasks[s:s + config.tasks_per_shard] for s in range(0, len(tasks), config.tasks_per_shard)]
    index, count = shard
    todo = [k for k in range(len(groups))
            if k % count == index and not (out_dir / _shard_name(k) / "meta.json").exists()]
    # The exact sample count is known from the statuses: check the disk first.
    needed = sum(len(choose_actions(status_cache.statuses(t), config, t))
                 for k in todo for t in groups[k]) * config.frames * config.resolution ** 2
    check_free_space(out_dir, needed, f"The dataset {out_dir.name} (its missing shards)")
    for k in todo:  # what a build killed while writing shard k left behind
        for stale in out_dir.glob(f"{_shard_name(k)}.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
    task_position = {t: i for i, t in enumerate(tasks)}
    with progress_bar(total=sum(len(groups[k]) for k in todo), unit="task", disable=not progress,
              desc=f"dataset {out_dir.name}") as bar:
        for k in todo:
            _build_shard(config, out_dir / _shard_name(k), groups[k], task_position,
                         status_cache, pool, bar)
    if all((out_dir / _shard_name(k) / "meta.json").exists() for k in range(len(groups))):
        return _write_manifest(config, out_dir, tasks, len(groups))
    return None


def _build_shard(config: DataConfig, folder: Path, task_ids: list, task_position: dict,
                 status_cache: StatusCache, pool: SimulatorPool, bar) -> None:
    from lfid.tasks import standard_actions

    candidates = standard_actions(config.num_actions)
    parts = {name: [] for name in ARRAYS}
    counts = {}
    for task_id in task_ids:
        statuses = status_cache.statuses(task_id)
        chosen = choose_actions(statuses, config, task_id)
        counts[task_id] = {"positives": int((statuses[chosen] == 1).sum()),
                           "negatives": int((statuses[chosen] == -1).sum())}
        frames = _frames_of(pool, task_id, candidates[chosen], chosen, statuses[chosen], config)
        parts["frames"].append(frames)
        parts["labels"].append((statuses[chosen] == 1).astype(np.uint8))
        parts["actions"].append(candidates[chosen])
        parts["action_index"].append(chosen.astype(np.int32))
        parts["task_index"].append(np.full(len(chosen), task_position[task_id], np.int32))
        bar.update()
    shape = (0, config.frames, config.resolution, config.resolution)
    empty = {"frames": np.zeros(shape, np.uint8), "labels": np.zeros(0, np.uint8),
             "actions": np.zeros((0, 3), np.float32), "action_index": np.zeros(0, np.int32),
             "task_index": np.zeros(0, np.int32)}
    tmp = folder.with_name(f"{folder.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    hashes = {}
    for name in ARRAYS:
        array = np.concatenate(parts[name]) if parts[name] else empty[name]
        np.save(tmp / f"{name}.npy", array)
        hashes[name] = sha256_file(tmp / f"{name}.npy")
    labels = np.concatenate(parts["labels"]) if parts["labels"] else empty["labels"]
    meta = {"tasks": task_ids, "samples": int(len(labels)), "counts": counts, "sha256": hashes}
    write_json_atomic(tmp / "meta.json", meta, indent=1)
    os.replace(tmp, folder)


def _frames_of(pool: SimulatorPool, task_id: str, actions: np.ndarray, chosen: np.ndarray,
               statuses: np.ndarray, config: DataConfig) -> np.ndarray:
    """uint8 (n, frames, R, R) for one task's chosen actions, checked against
    the cache's statuses (a mismatch means a corrupt cache)."""
    task_ids = [task_id] * len(actions)
    if len(actions) == 0:
        return np.zeros((0, config.frames, config.resolution, config.resolution), np.uint8)
    if config.degradation is not None:  # exp5: the clips of a dynamics model with a set error
        from lfid.degrade import Degradation, degraded_clips
        from lfid.evaluate import UNKNOWN

        clips = degraded_clips(pool, Degradation(**config.degradation), task_ids, actions,
                               chosen, config.frames, config.resolution)
        if not np.all((clips.known == UNKNOWN) | (clips.known == statuses)):
            raise LfidError(f"The simulator disagrees with the status cache on {task_id}; "
                            f"rebuild the cache.")
        return clips.frames
    # The workers downsample (in parallel, and 1/16 of the bytes travel at 64 px).
    if config.frames == 1:
        first = pool.first_frames(task_ids, actions, resolution=config.resolution)
        if not first.valid.all():
            raise LfidError(f"The status cache calls an invalid action of {task_id} valid; "
                            f"rebuild the cache.")
        return first.frames[:, None]
    rollouts = pool.rollouts(task_ids, actions, stride=60, max_frames=config.frames,
                             resolution=config.resolution)
    if not np.array_equal(rollouts.statuses, statuses):
        raise LfidError(f"The simulator disagrees with the status cache on {task_id}; "
                        f"rebuild the cache.")
    return np.stack([pad_rollout(f, config.frames) for f in rollouts.frames])


def _write_manifest(config: DataConfig, out_dir: Path, tasks: list, num_shards: int) -> dict:
    counts, shards, per_template = {}, [], {}
    for k in range(num_shards):
        folder = out_dir / _shard_name(k)
        meta = read_json(folder / "meta.json")
        if meta is None:
            raise LfidError(f"{folder / 'meta.json'} is unreadable; delete {folder} and build again.")
        counts.update(meta["counts"])
        shards.append({"name": folder.name, "samples": meta["samples"],
                       "meta_sha256": sha256_file(folder / "meta.json")})
    for template, ids in group_by_template(tasks).items():
        rows = [counts[t] for t in ids]
        per_template[template] = {
            "tasks": len(ids), "positives": sum(r["positives"] for r in rows),
            "negatives": sum(r["negatives"] for r in rows),
            "tasks_without_positives": sum(r["positives"] == 0 for r in rows)}
    manifest = {"format": FORMAT, "config": config.to_json(),
                "tasks": tasks, "shards": shards, "counts": counts, "per_template": per_template,
                "samples": sum(s["samples"] for s in shards),
                "positives": sum(v["positives"] for v in per_template.values()),
                "negatives": sum(v["negatives"] for v in per_template.values()),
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
