"""The status cache: the status of the first N standard actions of each task.

One int8 ``.npy`` file per task (-1 unsolved, 0 invalid, 1 solved), written to
a temporary name and renamed into place, so a file that exists is complete.
Several builders of one cache claim each task with a lock
(``actions-<N>/tasks/.locks``), so a task is simulated once. That makes a build resumable at any moment (a killed build leaves finished
tasks behind and redoes the one it was on), shardable without a merge step
(``--shard i/N`` takes every N-th task; shards write disjoint files into the
same folder), and reusable across eval setups and folds (a task's statuses do
not depend on the fold it is in).

Layout::

    <root>/actions-<N>/manifest.json     N, the action list's sha256, phyre version
    <root>/actions-<N>/tasks/00000-001.npy
    <root>/actions-<N>/builds/*.json     one record per build: tasks, source, time
    <root>/two_balls/actions-<N>/...     the same for the two_balls tier (its own
                                         6-d action list, tier in the manifest)

Where phyre's official 100k cache file is on disk (phyre's cache folder), it is
read instead of simulating, after a sample of its statuses is checked against
the simulator. It is never downloaded here.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
from lfid.progress import progress_bar

from lfid.errors import LfidError
from lfid.files import check_free_space, read_json, write_json_atomic
from lfid.locks import claim_each
from lfid.data.shipped import ShippedStatuses, load_shipped
from lfid.sim.simulator import Simulator
from lfid.phyre_b import actions_sha256
from lfid.tasks import BALL, check_tier, group_by_template, standard_actions, tier_of

FORMAT = 1
OFFICIAL_ACTIONS = 100_000
OFFICIAL_FILE = "simulation_cache.gz"
# How many pairs one pool call should hold: enough to keep every worker busy.
PAIRS_PER_CALL = 8192
# Statuses of a copied source (phyre's cache, lfid's shipped file) simulated
# again before any is written.
VERIFY_SAMPLE = 200


def official_cache_folder(tier: str = BALL) -> Path:
    """Where phyre keeps its downloaded 100k cache of ``tier`` (phyre's own rule)."""
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    root = Path(os.environ.get("PHYRE_CACHE_DIR", root / "phyre"))
    return root / "offline_simulation" / str(OFFICIAL_ACTIONS) / check_tier(tier)


def cache_folder(root: Path, num_actions: int, tier: str = BALL) -> Path:
    """Where the cache of ``tier``'s first N standard actions lives:
    ``root/actions-N`` for the ball tier (as before tiers),
    ``root/two_balls/actions-N`` for the other."""
    tier_root = Path(root) if check_tier(tier) == BALL else Path(root) / tier
    return tier_root / f"actions-{num_actions}"


def existing_cache(root: Path, num_actions: int, tier: str = BALL) -> Optional["StatusCache"]:
    """The cache at ``cache_folder(root, num_actions, tier)``, or None where
    none was made there yet."""
    if not (cache_folder(root, num_actions, tier) / "manifest.json").exists():
        return None
    return StatusCache(root, num_actions, tier=tier)


class StatusCache:
    """Statuses of the first ``num_actions`` standard actions, per task.

    Args:
        root: the cache root; this cache lives in ``root/actions-<N>``
            (``root/two_balls/actions-<N>`` for the two_balls tier).
        num_actions: N, 1..100000.
        create: make the folder and manifest where they do not exist.
        tier: the action tier of its tasks: "ball" or "two_balls".
    """

    def __init__(self, root: Path, num_actions: int, create: bool = False,
                 phyre_version: Optional[str] = None, tier: str = BALL):
        if not isinstance(num_actions, int) or not 1 <= num_actions <= OFFICIAL_ACTIONS:
            raise LfidError(f"The number of actions must be from 1 to {OFFICIAL_ACTIONS}, "
                            f"got {num_actions!r}.")
        self.num_actions = num_actions
        self.tier = check_tier(tier)
        self.root = Path(root)
        self.folder = cache_folder(root, num_actions, tier)
        self.tasks_dir = self.folder / "tasks"
        manifest_path = self.folder / "manifest.json"
        expected = {"format": FORMAT, "num_actions": num_actions,
                    "action_sha256": actions_sha256(self.actions())}
        if tier != BALL:  # ball manifests predate tiers
            expected["tier"] = tier
        manifest = read_json(manifest_path)
        if manifest is None:
            if not create:
                flag = "" if tier == BALL else " of two-ball tasks"
                raise LfidError(f"There is no status cache of {num_actions} actions{flag} in "
                                f"{root}; build one with `lfid cache build --actions "
                                f"{num_actions}`.")
            self.tasks_dir.mkdir(parents=True, exist_ok=True)
            manifest = dict(expected, phyre=phyre_version)
            write_json_atomic(manifest_path, manifest, indent=1)
        for key, value in expected.items():
            if manifest.get(key) != value:
                raise LfidError(f"The status cache at {self.folder} was made with another "
                                f"{key} ({manifest.get(key)!r}, expected {value!r}); "
                                f"delete it or choose another cache folder.")
        self.manifest = manifest

    def actions(self) -> np.ndarray:
        """float32 (N, 3 or 6): the tier's first N standard actions."""
        return standard_actions(self.num_actions, tier=self.tier)

    def _path(self, task_id: str) -> Path:
        if tier_of(task_id) != self.tier:
            raise LfidError(f"Task {task_id} is of the {tier_of(task_id)} tier, not this "
                            f"{self.tier}-tier status cache's ({self.folder}).")
        return self.tasks_dir / (task_id.replace(":", "-") + ".npy")

    def has(self, task_id: str) -> bool:
        return self._path(task_id).exists()

    def task_ids(self) -> list:
        """Sorted ids of the tasks whose statuses are stored."""
        return sorted(p.stem.replace("-", ":") for p in self.tasks_dir.glob("[0-9]*.npy"))

    def missing(self, task_ids: Sequence[str]) -> list:
        return [t for t in task_ids if not self.has(t)]

    def statuses(self, task_id: str) -> np.ndarray:
        """int8 (N,) statuses of ``task_id``'s first N standard actions."""
        path = self._path(task_id)
        try:
            row = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise LfidError(f"Task {task_id} is not in the status cache at {self.folder}; "
                            f"build it with `lfid cache build`.") from None
        except (OSError, ValueError) as error:
            raise LfidError(f"The status file {path} is unreadable ({error}); delete it and "
                            f"run `lfid cache build` again.") from None
        if row.dtype != np.int8 or row.shape != (self.num_actions,) or not np.isin(row, (-1, 0, 1)).all():
            raise LfidError(f"The status file {path} holds {row.dtype} {row.shape} data, not "
                            f"{self.num_actions} statuses; delete it and build again.")
        return row

    def matrix(self, task_ids: Sequence[str]) -> np.ndarray:
        """int8 (T, N) statuses, one row per task."""
        missing = self.missing(task_ids)
        if missing:
            raise LfidError(f"{len(missing)} of {len(task_ids)} tasks (first: {missing[0]}) are "
                            f"not in the status cache at {self.folder}; build them with "
                            f"`lfid cache build`.")
        return np.stack([self.statuses(t) for t in task_ids]) if task_ids else \
            np.zeros((0, self.num_actions), np.int8)

    def remove_partial_writes(self, task_id: str) -> None:
        """Delete the temporary files a killed writer of ``task_id`` left.

        Call it only while holding the task's claim (``lfid.locks``): then no
        live writer of this task owns one of them."""
        for stale in self.tasks_dir.glob(f".{self._path(task_id).stem}.*.tmp"):
            stale.unlink(missing_ok=True)

    def write(self, task_id: str, statuses: np.ndarray) -> None:
        statuses = np.asarray(statuses)
        if statuses.shape != (self.num_actions,):
            raise ValueError(f"expected {self.num_actions} statuses, got {statuses.shape}")
        path = self._path(task_id)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp")  # not *.npy: never listed
        with open(tmp, "wb") as stream:
            np.save(stream, statuses.astype(np.int8))
        os.replace(tmp, path)


def build_status_cache(cache: StatusCache, task_ids: Sequence[str], pool: Simulator,
                       shard: tuple = (0, 1), use_official: bool = True,
                       verify_sample: int = VERIFY_SAMPLE, progress: bool = True,
                       log: Callable[[str], None] = print, use_shipped: bool = False,
                       shipped: Optional[ShippedStatuses] = None) -> dict:
    """Fill ``cache`` for this shard's part of ``task_ids`` (every shard[1]-th
    task from shard[0]); returns the build record (also written to builds/).

    Statuses come, in this order, from a larger cache beside this one, from
    the ones lfid ships (``use_shipped``: ``shipped``, else the package's
    file, ``lfid.data.shipped``), from phyre's 100k cache on disk
    (``use_official``), else from the simulator. Copied statuses are checked
    on ``verify_sample`` simulated ones first.

    Several builders may fill one cache at once: each task is simulated by
    the one that claims it (``lfid.locks``); log: where waits are said."""
    index, count = shard
    mine = sorted(task_ids)[index::count]
    todo = cache.missing(mine)
    started = time.perf_counter()
    record = {"shard": [index, count], "tasks": mine, "built": todo, "source": "simulated",
              "phyre": pool.versions()["phyre"]}
    if todo:  # int8 statuses plus the .npy header, per task
        check_free_space(cache.folder, len(todo) * (cache.num_actions + 128),
                         f"The status cache of {len(todo)} tasks x {cache.num_actions} actions")
    remaining, reused = _copy_prefixes(cache, todo)
    sources = [f"{n} tasks from the prefix of actions-{size}" for size, n in sorted(reused.items())]
    if remaining and use_shipped:
        remaining, source = _copy_shipped(cache, remaining, pool, shipped, verify_sample)
        sources += [source] if source else []
    simulated = []
    official = official_cache_folder(cache.tier)
    if remaining and use_official and (official / OFFICIAL_FILE).exists():
        _copy_official(cache, remaining, pool, official, verify_sample)
        sources.append(f"phyre's cache at {official}, {verify_sample} statuses verified")
    elif remaining:
        simulated = _simulate(cache, remaining, pool, progress, log)
        sources.append("simulated")
    record["source"] = "; ".join(sources) if sources else "simulated"
    record["simulated"] = simulated
    record["seconds"] = round(time.perf_counter() - started, 2)
    record["simulations_per_second"] = (
        round(len(simulated) * cache.num_actions / record["seconds"], 1)
        if simulated and record["seconds"] > 0 else None)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    write_json_atomic(cache.folder / "builds" / f"{stamp}-shard-{index}-of-{count}.json", record,
                      indent=1)
    return record


def _copy_prefixes(cache: StatusCache, todo: list) -> tuple:
    """Take each task's statuses from a cache of more actions beside this one
    where it has the task: any prefix of the standard list is the same list,
    so the first N of its statuses are this cache's (no action is simulated
    twice, e.g. the test split's 10k candidates from a 100k cache). Returns
    (the tasks still to do, {larger cache's N: tasks taken from it})."""
    larger = []
    for folder in sorted(cache.folder.parent.glob("actions-*")):
        try:
            size = int(folder.name.split("-", 1)[1])
        except ValueError:
            continue
        if size > cache.num_actions:
            try:
                larger.append(StatusCache(cache.root, size, tier=cache.tier))
            except LfidError:  # not a cache, or one made otherwise: not a source
                continue
    remaining, reused = [], {}
    for task_id in todo:
        source = next((c for c in larger if c.has(task_id)), None)
        if source is None:
            remaining.append(task_id)
            continue
        cache.write(task_id, source.statuses(task_id)[:cache.num_actions])
        reused[source.num_actions] = reused.get(source.num_actions, 0) + 1
    return remaining, reused


def _simulate(cache: StatusCache, todo: list, pool: Simulator, progress: bool,
              log: Callable[[str], None] = print) -> list:
    """Simulate the tasks of ``todo`` that no other builder holds or has
    built (each claimed with a lock, ``lfid.locks``); returns those this
    builder simulated."""
    actions = cache.actions()
    per_call = max(1, PAIRS_PER_CALL // cache.num_actions)
    simulated = []
    claims = claim_each(todo, cache._path, cache.has,
                        lambda t: f"the statuses of {t} in {cache.folder.name}", log,
                        batch=per_call)
    with progress_bar(total=len(todo), desc=f"status cache ({cache.num_actions} actions)", unit="task",
              disable=not progress) as bar:
        for batch in claims:
            statuses = pool.statuses([t for t in batch for _ in range(len(actions))],
                                     np.tile(actions, (len(batch), 1)))
            for row, task_id in enumerate(batch):
                cache.remove_partial_writes(task_id)
                cache.write(task_id, statuses[row * len(actions):(row + 1) * len(actions)])
            simulated += batch
            bar.update(len(batch))
        bar.update(len(todo) - bar.n)  # the tasks another builder simulated
    return simulated


def _copy_official(cache: StatusCache, todo: list, pool: Simulator, folder: Path,
                   verify_sample: int) -> None:
    official_actions, statuses = pool.phyre_official_cache(folder, todo, cache.num_actions)
    if not np.array_equal(official_actions, cache.actions()):
        raise LfidError(f"phyre's cache at {folder} does not use the standard action list; "
                        f"move it away or pass --no-official to simulate instead.")
    verify_statuses(pool, todo, official_actions, statuses, verify_sample,
                    f"phyre's cache at {folder}", "move it away or pass --no-official")
    for task_id, row in zip(todo, statuses):
        cache.write(task_id, row)


def _copy_shipped(cache: StatusCache, todo: list, pool: Simulator,
                  shipped: Optional[ShippedStatuses], verify_sample: int) -> tuple:
    """Write the tasks of ``todo`` that lfid's shipped statuses hold, once a
    sample of them agrees with the simulator; returns (the tasks still to do,
    the record's source line, or None where it gave none)."""
    shipped = load_shipped() if shipped is None else shipped
    if shipped is None or shipped.phyre != pool.versions()["phyre"]:
        return todo, None
    held = shipped.tasks_for(cache.num_actions, cache.tier)
    taken = [t for t in todo if t in held]
    if not taken:
        return todo, None
    statuses = shipped.rows(taken, cache.num_actions)
    checked = min(verify_sample, statuses.size)
    verify_statuses(pool, taken, cache.actions(), statuses, checked, "lfid's shipped statuses",
                    "simulate them with `lfid cache build --no-shipped`, and report it")
    for task_id, row in zip(taken, statuses):
        cache.write(task_id, row)
    return ([t for t in todo if t not in held],
            f"{len(taken)} tasks from lfid's shipped statuses, {checked} verified")


def verify_statuses(pool: Simulator, task_ids: list, actions: np.ndarray,
                    statuses: np.ndarray, sample: int, source: str, remedy: str) -> None:
    """Simulate ``sample`` (task, action) pairs drawn from ``statuses``
    (int8 (len(task_ids), N)) and refuse the source where one disagrees."""
    rng = np.random.default_rng(0)
    rows = rng.integers(0, len(task_ids), sample)
    cols = rng.integers(0, statuses.shape[1], sample)
    simulated = pool.statuses([task_ids[r] for r in rows], actions[cols])
    wrong = np.flatnonzero(simulated != statuses[rows, cols])
    if len(wrong):
        r, c = rows[wrong[0]], cols[wrong[0]]
        raise LfidError(f"Of {sample} sampled statuses of {source}, {len(wrong)} disagree with "
                        f"the simulator (first: task {task_ids[r]}, action {c}); {remedy}.")


def describe_cache(cache: StatusCache, task_ids: Optional[Sequence[str]] = None) -> str:
    """Per-template counts: tasks stored, valid and solved shares."""
    task_ids = cache.task_ids() if task_ids is None else [t for t in task_ids if cache.has(t)]
    lines = [f"status cache {cache.folder}: {len(task_ids)} tasks x {cache.num_actions} actions",
             f"{'template':>8} {'tasks':>5} {'valid %':>8} {'solved % of valid':>18} "
             f"{'tasks with a solution':>22}"]
    for template, ids in group_by_template(task_ids).items():
        block = cache.matrix(ids)
        valid = int((block != 0).sum())
        lines.append(f"{template:>8} {len(ids):>5} {100 * valid / block.size:8.1f} "
                     f"{100 * (block == 1).sum() / max(valid, 1):18.2f} "
                     f"{int((block == 1).any(axis=1).sum()):>22}")
    return "\n".join(lines)
