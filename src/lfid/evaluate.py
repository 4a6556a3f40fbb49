"""The AUCCESS protocol every peer uses, through the simulator pool.

For each test task: score the first K standard actions, walk them in
descending score order (ties: lower candidate index first), simulate each,
skip invalid ones (they cost no attempt), and stop at the first success or
after 100 valid attempts. A scorer only maps (task, candidates) to scores and
declares what it needs to see (nothing, first frames, or rollouts); the
evaluator fetches exactly that, so only the attempted actions are simulated
unless the scorer itself needs rollouts.

Attempts are made in rounds across all unfinished tasks, so every pool call
holds hundreds of pairs and keeps the workers busy. A task's record is
appended to ``progress.jsonl`` in the output folder as soon as it finishes;
an interrupted evaluation started again with the same configuration skips
those tasks. ``--shard i/N`` (or RANK/WORLD_SIZE under torchrun) evaluates
every N-th task; ``merge_results`` joins the shards.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional, Protocol, Sequence

import numpy as np
from lfid.progress import progress_bar

from lfid.errors import LfidError
from lfid.files import read_json, write_json_atomic
from lfid.locks import claim
from lfid.stopping import StopRequest
from lfid.version import code_version
from lfid.metrics import MAX_ATTEMPTS, TaskRecord, auccess, auccess_by_group
from lfid.online import attempts_json, evaluate_online, is_online
from lfid.overlap import prefetched
from lfid.sim.simulator import Simulator
from lfid.sim.protocol import UNKNOWN_STATUS
from lfid.tasks import (check_eval_setup, split_tasks, standard_actions, template_of,
                        tier_of_setup)

NEEDS_NOTHING, NEEDS_FIRST_FRAMES, NEEDS_ROLLOUTS = "nothing", "first_frames", "rollouts"
NEEDS_SCENES = "scenes"  # each task's initial scene, without the ball (PHYRE's DQN)
# What a scorer may need for a heat map: each action scored on its own, with
# no rollout (first frames: LfI and AD runs; scenes: DQN runs).
MAPPABLE_NEEDS = (NEEDS_FIRST_FRAMES, NEEDS_SCENES)
RESULTS_NAME, PROGRESS_NAME = "results.json", "progress.jsonl"


def model_needs(scoring_input: str, num_frames: int) -> str:
    """What a model scorer needs to see: its tasks' scenes where it takes the
    action as numbers, first frames where it reads the first frame alone (an
    image model, or a 1-frame clip: rendered in one simulator step where a
    rollout would simulate the whole run), else rollouts."""
    if scoring_input == "scene":
        return NEEDS_SCENES
    return NEEDS_FIRST_FRAMES if scoring_input == "image" or num_frames == 1 else NEEDS_ROLLOUTS


class Scorer(Protocol):
    """Scores candidate actions of tasks; higher means 'try earlier'.

    ``needs`` says what ``score`` is given as ``inputs``: NEEDS_NOTHING (None),
    NEEDS_FIRST_FRAMES (a FirstFrames of the pairs), NEEDS_ROLLOUTS (a
    Rollouts of the pairs at stride 60, truncated to ``max_frames`` where
    the scorer has it) or NEEDS_SCENES (a TaskScenes of the pairs' tasks,
    nothing per action). A scorer may also have
    ``resolution`` (frames arrive downsampled to it) and ``max_frames``, or
    fetch its own inputs with ``fetch(pool, task_ids, candidate_indices,
    actions)``, which returns an object whose ``known`` (int8 (N,)) holds the
    statuses its simulations revealed, UNKNOWN elsewhere (exp5's degraded
    dynamics: rollouts of perturbed actions reveal nothing).
    """

    name: str
    needs: str

    def describe(self) -> dict:
        """JSON-able configuration, stored in results.json."""

    def score(self, task_ids: Sequence[str], candidate_indices: np.ndarray,
              actions: np.ndarray, inputs) -> np.ndarray:
        """float (N,) scores of pairs (task_ids[i], actions[i]);
        candidate_indices[i] is the action's index in the standard list."""


@dataclass
class RandomScorer:
    """PHYRE's RAND baseline exactly as PHYRE ran it (its RandomAgent): every
    task tries the standard action list in its own order (the same order for
    all tasks), so the attempts are the first 100 valid actions. No seed: the
    standard list is itself PHYRE's seeded random sample. The published 13.7
    (within, folds 0-9) is this agent; here it gives 13.44 on within fold 0
    and 13.34 on fold 5 (500 test tasks, 10,000 candidates)."""

    name: str = "random"
    needs: str = NEEDS_NOTHING

    def describe(self) -> dict:
        return {"name": self.name, "order": "standard"}

    def score(self, task_ids, candidate_indices, actions, inputs):
        return -np.asarray(candidate_indices, dtype=np.float64)


@dataclass
class ShuffledRandomScorer:
    """A random baseline that draws a fresh order per task, seeded per
    (seed, task), so the order of a task is the same however tasks are
    sharded. On within fold 0's 500 test tasks (10,000 candidates) it gave
    15.12 with seed 0 and 14.86 over seeds 0-2, against RAND's 13.44: seed
    0 minus RAND is 1.68 [-0.35, 3.75], within the noise of one fold."""

    seed: int = 0
    name: str = "random-shuffled"
    needs: str = NEEDS_NOTHING

    def describe(self) -> dict:
        return {"name": self.name, "seed": self.seed}

    def score(self, task_ids, candidate_indices, actions, inputs):
        scores = np.empty(len(task_ids))
        for task_id in dict.fromkeys(task_ids):
            rows = np.flatnonzero(np.asarray(task_ids) == task_id)
            rng = np.random.default_rng([self.seed, zlib.crc32(task_id.encode())])
            scores[rows] = rng.random(int(candidate_indices[rows].max()) + 1)[candidate_indices[rows]]
        return scores


def memorize_counts(statuses: np.ndarray) -> tuple:
    """PHYRE's MEM counts of each action from training statuses int8 (T, K):
    (solved float (K,), denominator float (K,) = solved + unsolved + 1); the
    score is their ratio, so that invalid-everywhere actions and rarely valid
    ones rank low."""
    solved = (statuses > 0).sum(axis=0).astype(np.float64)
    unsolved = (statuses < 0).sum(axis=0)
    return solved, solved + unsolved + 1.0


def memorize_scores(statuses: np.ndarray) -> np.ndarray:
    """PHYRE's MEM score of each action: solved / (solved + unsolved + 1)."""
    solved, denominator = memorize_counts(statuses)
    return solved / denominator


@dataclass
class MemorizeScorer:
    """PHYRE's memorisation baseline (MEM, its MemoizeAgent): candidates
    ranked by their ``memorize_scores`` on the training tasks; the same order
    for every task, or, as PHYRE does when the test templates are exactly the
    training templates (the within-template setup), one order per template
    from that template's training tasks. PHYRE ranks all 100k actions; this
    one ranks the first K of its status cache (``describe()['actions']``).

    With a ``test_simulation_weight`` w > 0 it is PHYRE's MEM-O, an online
    scorer (``lfid.online``): after each test task, every valid attempt adds
    w to its action's denominator and w to its solved count where it solved
    the task, as ``MemoizeAgent._eval`` does (PHYRE: 10 on ball cross, 1 on
    two-ball cross).

    solved, denominators: template -> float (K,); the key "*" serves every
    other template; the score is their ratio.
    """

    solved: dict
    denominators: dict
    source: dict = field(default_factory=dict)
    test_simulation_weight: float = 0.0
    name: str = "mem"
    needs: str = NEEDS_NOTHING

    def __post_init__(self):
        weight = self.test_simulation_weight
        if not isinstance(weight, (int, float)) or isinstance(weight, bool) or \
                not 0 <= weight <= 1000:
            raise LfidError(f"MEM's test-simulation weight must be a number from 0 to 1000, "
                            f"got {weight!r}.")
        if weight > 0:
            self.name = "mem-o"
        # Updated in place by observe: copies, so the caller's arrays stay.
        self.solved = {k: np.array(v, np.float64) for k, v in self.solved.items()}
        self.denominators = {k: np.array(v, np.float64) for k, v in self.denominators.items()}

    @property
    def online(self) -> bool:
        return self.test_simulation_weight > 0

    @classmethod
    def from_statuses(cls, train_task_ids: Sequence[str], train_statuses: np.ndarray,
                      test_task_ids: Sequence[str], source: Optional[dict] = None,
                      test_simulation_weight: float = 0.0) -> "MemorizeScorer":
        """train_statuses: int8 (len(train_task_ids), K) from the status cache."""
        train_templates = np.array([template_of(t) for t in train_task_ids])
        test_templates = {template_of(t) for t in test_task_ids}
        counts = {"*": memorize_counts(train_statuses)}
        template_aware = test_templates == set(train_templates)
        if template_aware:
            for template in sorted(test_templates):
                counts[template] = memorize_counts(train_statuses[train_templates == template])
        info = {"train_tasks": len(train_task_ids), "template_aware": template_aware}
        return cls(solved={k: v[0] for k, v in counts.items()},
                   denominators={k: v[1] for k, v in counts.items()},
                   source={**info, **(source or {})},
                   test_simulation_weight=test_simulation_weight)

    @classmethod
    def from_cache(cls, cache, train_task_ids: Sequence[str], test_task_ids: Sequence[str],
                   learned_from: str, test_simulation_weight: float = 0.0) -> "MemorizeScorer":
        """MEM from the rows of ``train_task_ids`` in a ``lfid.data.cache.StatusCache``
        (its K actions are the candidates it ranks), recorded with its source."""
        return cls.from_statuses(train_task_ids, cache.matrix(train_task_ids), test_task_ids,
                                 source={"status_cache": str(cache.folder),
                                         "learned_from": learned_from},
                                 test_simulation_weight=test_simulation_weight)

    def describe(self) -> dict:
        described = {"name": self.name, "actions": int(len(self.solved["*"])), **self.source}
        if self.online:  # only where set, so MEM's evaluations keep their fingerprints
            described["test_simulation_weight"] = float(self.test_simulation_weight)
        return described

    def _key(self, task_id: str) -> str:
        template = template_of(task_id)
        return template if template in self.solved else "*"

    def score(self, task_ids, candidate_indices, actions, inputs):
        known = len(self.solved["*"])
        if int(candidate_indices.max()) >= known:
            raise LfidError(
                f"The memorisation baseline knows the first {known} actions but "
                f"{int(candidate_indices.max()) + 1} candidates were asked for; use "
                f"--candidates {known} or a status cache of more actions.")
        keys = [self._key(t) for t in task_ids]
        return np.array([self.solved[k][i] / self.denominators[k][i]
                         for k, i in zip(keys, candidate_indices)], dtype=np.float64)

    def observe(self, pool, task_id, candidate_indices, actions, statuses) -> None:
        """MEM-O: the task's valid attempts weighed into their actions' rates."""
        if not self.online:
            return
        key, weight = self._key(task_id), self.test_simulation_weight
        statuses = np.asarray(statuses)
        valid = np.asarray(candidate_indices)[statuses != 0]
        # np.add.at: an action attempted twice (it cannot be: the walk visits
        # each candidate once) would still count twice, as PHYRE's loop does.
        np.add.at(self.denominators[key], valid, weight)
        np.add.at(self.solved[key], valid, weight * (statuses[statuses != 0] > 0))


def memorize_training_split(split: str) -> str:
    """The fold split MEM learns from when ``split`` is evaluated: train + dev
    for the test split, as PHYRE does; train alone for dev; never the
    evaluated split itself."""
    if split == "test":
        return "train+dev"
    if split == "dev":
        return "train"
    raise LfidError(f"MEM is evaluated on the dev or test split, not {split!r}.")


@dataclass(frozen=True)
class EvalConfig:
    """What an evaluation runs on. Validated on creation.

    eval_setup, fold, split: the fold's split whose tasks are evaluated.
    candidates: the first K standard actions scored per task (PHYRE: 10000).
    tasks: a subset of the split's tasks (CPU-scale runs); None means all.
    shard: (index, count): evaluate every count-th task from index.
    lookahead: most candidates of one task simulated per round once few
        tasks remain (simulations past a task's stopping point are wasted,
        but rounds of a handful of pairs would leave workers idle).
    """

    eval_setup: str = "ball_within_template"
    fold: int = 0
    split: str = "test"
    candidates: int = 10_000
    tasks: Optional[tuple] = None
    shard: tuple = (0, 1)
    lookahead: int = 4

    def __post_init__(self):
        check_eval_setup(self.eval_setup, self.fold)
        if self.split not in ("train", "dev", "test"):
            raise LfidError(f"Unknown split {self.split!r}; choose train, dev or test.")
        if not isinstance(self.candidates, int) or not 1 <= self.candidates <= 100_000:
            raise LfidError(f"candidates must be an integer from 1 to 100000, got {self.candidates!r}.")
        index, count = self.shard
        if not (isinstance(index, int) and isinstance(count, int) and 0 <= index < count):
            raise LfidError(f"shard must be i/N with 0 <= i < N, got {index}/{count}.")
        if not isinstance(self.lookahead, int) or self.lookahead < 1:
            raise LfidError(f"lookahead must be a positive integer, got {self.lookahead!r}.")

    def fingerprint(self, scorer: Scorer) -> str:
        payload = json.dumps({"config": asdict(self), "scorer": scorer.describe()}, sort_keys=True,
                             default=list)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def parse_shard(text: Optional[str]) -> tuple:
    """'i/N' -> (i, N); None -> RANK/WORLD_SIZE where torchrun set them, else (0, 1)."""
    if text is None:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        return (int(os.environ.get("RANK", "0")), world) if world > 1 else (0, 1)
    try:
        index, count = (int(part) for part in text.split("/"))
    except ValueError:
        raise LfidError(f"--shard must look like i/N (for example 0/4), got {text!r}.") from None
    return index, count


def select_tasks(config: EvalConfig) -> list:
    """The tasks this shard evaluates, sorted."""
    tasks = split_tasks(config.eval_setup, config.fold, config.split, config.tasks)
    index, count = config.shard
    return tasks[index::count]


@dataclass(frozen=True)
class TaskScenes:
    """The initial scenes of a chunk's tasks: ``scenes[i]`` uint8 (R, R) is
    ``task_ids[i]``'s, without the ball (row 0 at the bottom of the scene)."""

    task_ids: tuple
    scenes: np.ndarray


def task_scenes(pool: Simulator, task_ids, resolution: Optional[int]) -> TaskScenes:
    """The distinct tasks of ``task_ids`` and their scenes, downsampled as
    the scene datasets' (``lfid.data.build``, frames 0)."""
    from lfid.sim.frames import downsample

    distinct = tuple(dict.fromkeys(task_ids))
    scenes = pool.initial_scenes(list(distinct))
    return TaskScenes(distinct, downsample(scenes, resolution or scenes.shape[-1]))


def fetch_inputs(pool: Simulator, scorer: Scorer, task_ids, actions):
    """What the scorer needs, at its ``resolution`` where it has one (the
    workers downsample), for rollouts at most its ``max_frames`` frames."""
    needs, resolution = scorer.needs, getattr(scorer, "resolution", None)
    if needs == NEEDS_NOTHING:
        return None
    if needs == NEEDS_SCENES:
        return task_scenes(pool, task_ids, resolution)
    if needs == NEEDS_FIRST_FRAMES:
        return pool.first_frames(task_ids, actions, resolution=resolution)
    if needs == NEEDS_ROLLOUTS:
        # Only the frames the scorer reads are simulated (4 frames: 181 of
        # up to 1,000 steps); the statuses they leave UNKNOWN are simulated
        # as attempts, at most 100 per task.
        max_frames = getattr(scorer, "max_frames", None)
        return pool.rollouts(task_ids, actions, stride=60, resolution=resolution,
                             max_frames=max_frames, truncate=max_frames is not None)
    raise LfidError(f"A scorer needs {needs!r}; known needs: nothing, first_frames, rollouts, "
                    f"scenes.")


def rank_candidates(scores: np.ndarray, invalid: Optional[np.ndarray] = None) -> np.ndarray:
    """Candidate indices in descending score order; ties by lower index.
    invalid: bool (K,), candidates known to be invalid, ranked last whatever
    their scores (unscored: the walk skips them at no attempt wherever they
    stand, so the order of the valid ones, and so every attempt, is the same)."""
    scores = np.asarray(scores, dtype=np.float64)
    invalid = np.zeros(len(scores), bool) if invalid is None else np.asarray(invalid, bool)
    if not np.isfinite(scores[~invalid]).all():
        raise LfidError("A scorer returned NaN or infinite scores; check the model.")
    return np.lexsort((np.arange(len(scores)), -np.where(invalid, 0.0, scores), invalid))


UNKNOWN = UNKNOWN_STATUS  # a candidate status that scoring did not reveal


def _revealed_statuses(needs: str, inputs, count: int) -> np.ndarray:
    """int8 (count,) statuses that the scorer's inputs already tell: a first
    frame's validity verdict equals simulate_action's (so invalid candidates
    need no simulation), and a rollout gives the status itself."""
    known = np.full(count, UNKNOWN, np.int8)
    if needs == NEEDS_FIRST_FRAMES:
        known[~inputs.valid] = 0
    elif needs == NEEDS_ROLLOUTS:
        known[:] = inputs.statuses
    return known


def _score_valid(scorer: Scorer, task_ids: list, indices: np.ndarray, actions: np.ndarray,
                 inputs, known: np.ndarray) -> np.ndarray:
    """float (N,) scores of a chunk's pairs, 0 for those ``known`` invalid, which are not
    scored where the inputs can be cut (``take`` of FirstFrames and Rollouts): a quarter of
    PHYRE-B's first 1,000 standard actions are invalid, and their scores decide nothing."""
    take = getattr(inputs, "take", None)
    rows = np.arange(len(known)) if take is None else np.flatnonzero(known != 0)
    scores = np.zeros(len(known))
    if len(rows):
        got = np.asarray(scorer.score([task_ids[i] for i in rows], indices[rows], actions[rows],
                                      inputs if len(rows) == len(known) else take(rows)))
        if got.shape != (len(rows),):
            raise LfidError(f"Scorer {scorer.name!r} returned scores of shape {got.shape} for "
                            f"{len(rows)} pairs.")
        scores[rows] = got
    return scores


def score_tasks(scorer: Scorer, tasks: Sequence[str], candidates: np.ndarray,
                pool: Simulator, chunk: int = 2048, progress: bool = True,
                stop: Optional[StopRequest] = None) -> tuple:
    """({task: int (K,) candidate order}, {task: int8 (K,) statuses revealed
    by scoring, UNKNOWN elsewhere}).

    The tasks' (task, candidate) pairs are scored in chunks of ``chunk``
    pairs that run across task boundaries (whole pool calls and model
    batches however small K is), and the simulator pool renders or rolls out
    the next chunk in a background thread while the scorer scores the
    current one. stop: a Ctrl-C is honoured between chunks."""
    k = len(candidates)
    total = len(tasks) * k
    scores = np.empty(total)
    known = np.full(total, UNKNOWN, np.int8)
    fetch = getattr(scorer, "fetch", None)

    def load(start: int) -> tuple:
        pairs = np.arange(start, min(start + chunk, total))
        indices = pairs % k
        task_ids = [tasks[i] for i in pairs // k]
        if fetch is not None:
            inputs = fetch(pool, task_ids, indices, candidates[indices])
        else:
            inputs = fetch_inputs(pool, scorer, task_ids, candidates[indices])
        return pairs, task_ids, indices, inputs

    with progress_bar(total=len(tasks), desc=f"scoring ({scorer.name})", unit="task",
                      disable=not progress) as bar:
        for pairs, task_ids, indices, inputs in prefetched(
                lambda s=s: load(s) for s in range(0, total, chunk)):
            if stop is not None:
                stop.check()
            known[pairs] = inputs.known if fetch is not None else \
                _revealed_statuses(scorer.needs, inputs, len(pairs))
            scores[pairs] = _score_valid(scorer, task_ids, indices, candidates[indices], inputs,
                                         known[pairs])
            bar.update((pairs[-1] + 1) // k - pairs[0] // k)  # tasks whose last pair this was
    orders = {t: rank_candidates(scores[i * k:(i + 1) * k], known[i * k:(i + 1) * k] == 0)
              for i, t in enumerate(tasks)}
    revealed = {t: known[i * k:(i + 1) * k] for i, t in enumerate(tasks)}
    return orders, revealed


@dataclass
class _TaskState:
    order: np.ndarray
    known: np.ndarray
    position: int = 0
    attempts: int = 0
    simulations: int = 0
    solved: bool = False
    done: bool = False

    def take(self, status: int) -> None:
        """Account for the status of the candidate at ``position``."""
        self.position += 1
        if status != 0:
            self.attempts += 1
            self.solved = bool(status == 1)
        if self.solved or self.attempts == MAX_ATTEMPTS or self.position == len(self.order):
            self.done = True


def attempt_tasks(orders: dict, revealed: dict, candidates: np.ndarray, pool: Simulator,
                  lookahead: int, on_finished, progress: bool = True,
                  stop: Optional[StopRequest] = None) -> None:
    """Walk each task's order, simulating (in rounds across tasks) only the
    candidates whose status scoring did not reveal, and call
    ``on_finished(task_id, TaskRecord, simulations)`` as each task ends.
    stop: a Ctrl-C is honoured between rounds."""
    states = {t: _TaskState(order, revealed[t]) for t, order in orders.items()}
    # One candidate per task per round while many tasks are open; more when
    # few are, so that a round still gives every worker a chunk.
    target = 64 * pool.num_workers
    with progress_bar(total=len(states), desc="attempting", unit="task", disable=not progress) as bar:
        def settle(task_id: str, state: _TaskState) -> None:
            # Use every status already known at the head of the order.
            while not state.done and state.known[state.order[state.position]] != UNKNOWN:
                state.take(int(state.known[state.order[state.position]]))
            if state.done:
                on_finished(task_id, TaskRecord(state.attempts, state.solved), state.simulations)
                bar.update()

        for task_id, state in states.items():
            settle(task_id, state)
        while True:
            active = [t for t, s in states.items() if not s.done]
            if not active:
                return
            if stop is not None:
                stop.check()
            per_task = int(min(lookahead, max(1, -(-target // len(active)))))
            pair_tasks, pair_indices, owners = [], [], []
            for task_id in active:
                state = states[task_id]
                ahead = state.order[state.position:state.position + per_task]
                ahead = ahead[state.known[ahead] == UNKNOWN]
                pair_tasks += [task_id] * len(ahead)
                pair_indices.append(ahead)
                owners.append((task_id, ahead))
            statuses = pool.statuses(pair_tasks, candidates[np.concatenate(pair_indices)])
            offset = 0
            for task_id, ahead in owners:
                state = states[task_id]
                state.known[ahead] = statuses[offset:offset + len(ahead)]
                state.simulations += len(ahead)
                offset += len(ahead)
                settle(task_id, state)


def _json_object(line: str) -> Optional[dict]:
    try:
        header = json.loads(line)
    except ValueError:
        return None
    return header if isinstance(header, dict) else None


def _read_progress(path: Path, fingerprint: str) -> dict:
    """Finished tasks of an earlier run with the same configuration.

    A kill can cut the file at any byte. Whole lines before the cut are kept;
    the file is rewritten (atomically) to exactly those lines, so the next
    record starts on a line of its own instead of joining the cut one."""
    if not path.exists():
        return {}
    lines = path.read_text().split("\n")
    header = _json_object(lines[0])
    if header is None and len(lines) == 1:  # killed while writing the header itself
        path.unlink()
        return {}
    if header is None or header.get("fingerprint") != fingerprint:
        raise LfidError(f"{path.parent} holds an evaluation with another configuration; "
                        f"choose another --out folder or delete that one.")
    done, kept = {}, [lines[0]]
    # The last element is what follows the final newline: '' for a whole file.
    for line in lines[1:-1]:
        row = _json_object(line)
        if row is None or "task" not in row:
            break  # a cut line (only the last can be): that task is redone
        done[row["task"]] = row
        kept.append(line)
    if len(kept) != len(lines) - 1 or lines[-1] != "":
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("\n".join(kept) + "\n")
        os.replace(tmp, path)
    return done


def _finished(out_dir: Path, config: EvalConfig, scorer: Scorer) -> Optional[dict]:
    """The results.json of this very evaluation in ``out_dir``, if it is there."""
    results = read_json(out_dir / RESULTS_NAME)
    if results is None or results.get("config") != json.loads(json.dumps(asdict(config))) \
            or results.get("scorer") != json.loads(json.dumps(scorer.describe())):
        return None
    return results


def evaluate(scorer: Scorer, config: EvalConfig, pool: Simulator, out_dir: Path,
             progress: bool = True, log: Callable[[str], None] = print) -> dict:
    """Run the protocol for this shard's tasks; write and return results.json's content.

    The output folder is claimed first (``lfid.locks``): a second evaluation
    into it waits (saying so through ``log``) and then returns the results
    the first wrote; one whose holder died resumes from its progress file."""
    out_dir = Path(out_dir)
    # Ctrl-C from here on is a flag, checked between chunks and rounds, so
    # it never lands in a finaliser (where Python would drop it).
    with StopRequest() as stop, claim(out_dir, f"the evaluation {out_dir.name}",
                                      lambda: _finished(out_dir, config, scorer) is not None,
                                      log) as mine:
        if not mine:
            return _finished(out_dir, config, scorer)
        return _evaluate(scorer, config, pool, out_dir, progress, stop)


def _evaluate(scorer: Scorer, config: EvalConfig, pool: Simulator, out_dir: Path,
              progress: bool, stop: StopRequest) -> dict:
    started = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    fingerprint = config.fingerprint(scorer)
    progress_path = out_dir / PROGRESS_NAME
    done = _read_progress(progress_path, fingerprint)
    if not progress_path.exists():
        progress_path.write_text(json.dumps({"fingerprint": fingerprint}) + "\n")

    tasks = select_tasks(config)
    # The tier's standard list: (x, y, r) per red ball, one or two balls.
    candidates = standard_actions(config.candidates, tier=tier_of_setup(config.eval_setup))
    todo = [t for t in tasks if t not in done]
    stop.check()
    with open(progress_path, "a") as log:
        def finished(task_id, record, simulations, attempted=None, statuses=None):
            row = {"task": task_id, **record.to_json(), "simulations": simulations}
            if attempted is not None:  # an online scorer's: replayed on resume
                row["attempted"] = attempts_json(attempted, statuses)
            done[task_id] = row
            log.write(json.dumps(row) + "\n")
            log.flush()

        if is_online(scorer):
            if config.shard[1] > 1:
                raise LfidError(f"{scorer.name} learns from each test task's attempts in turn, "
                                f"so its tasks cannot be split into shards; run it unsharded.")
            def rank(task_id):
                orders, revealed = score_tasks(scorer, [task_id], candidates, pool,
                                               progress=False)
                return orders[task_id], revealed[task_id]

            evaluate_online(scorer, tasks, candidates, pool, done, rank, finished,
                            progress=progress, stop=stop)
        else:
            orders, revealed = score_tasks(scorer, todo, candidates, pool, progress=progress,
                                           stop=stop)
            attempt_tasks(orders, revealed, candidates, pool, config.lookahead, finished,
                          progress=progress, stop=stop)

    results = build_results(config, scorer.describe(), {t: done[t] for t in tasks},
                            seconds=time.perf_counter() - started, needs=scorer.needs)
    write_json_atomic(out_dir / RESULTS_NAME, results, indent=1)
    return results


def build_results(config: EvalConfig, scorer: dict, rows: dict, seconds: float,
                  needs: str) -> dict:
    """results.json's content from per-task rows {task: {attempts, solved, simulations}}.

    ``simulations`` counts the attempts simulated through the pool; scoring
    inputs (first frames: one simulator step each; rollouts) come on top,
    ``candidates`` per task where the scorer needs them."""
    records = {t: TaskRecord.from_json(r) for t, r in sorted(rows.items())}
    if not records:
        raise LfidError("No task was evaluated; check the task selection and shard.")
    simulations = sum(int(r.get("simulations", 0)) for r in rows.values())
    return {
        "auccess": auccess(records.values()),
        "eval_setup": config.eval_setup,
        "fold": config.fold,
        "split": config.split,
        "candidates": config.candidates,
        "scorer": scorer,
        "num_tasks": len(records),
        "solved": sum(r.solved for r in records.values()),
        "simulations": simulations,
        "simulations_per_task": simulations / len(records),
        "scorer_needs": needs,
        "scoring_inputs_per_task": 0 if needs == NEEDS_NOTHING else config.candidates,
        "seconds": round(seconds, 2),
        "per_template": auccess_by_group(records, template_of),
        "tasks": {t: dict(records[t].to_json(), simulations=int(rows[t].get("simulations", 0)))
                  for t in records},
        "config": asdict(config),
        "code_version": code_version(),
    }


def merge_results(paths: Sequence[Path]) -> dict:
    """Join shard results of one evaluation into one results dict."""
    from lfid.results_file import read_results

    shards = [read_results(p) for p in paths]
    if not shards:
        raise LfidError("Nothing to merge; pass the shards' results.json files.")
    first = shards[0]
    keys = ("eval_setup", "fold", "split", "candidates", "scorer")
    for path, shard in zip(paths, shards):
        if any(shard[k] != first[k] for k in keys):
            raise LfidError(f"{path} is from another evaluation than {paths[0]} "
                            f"(differs in {[k for k in keys if shard[k] != first[k]]}).")
    if not all(isinstance(s.get("config"), dict) and isinstance(s["config"].get("shard"), list)
               and len(s["config"]["shard"]) == 2 for s in shards):
        raise LfidError("A shard's results.json records no shard (i/N); merge the results.json "
                        "files of one `lfid evaluate --shard` run.")
    counts = {tuple(s["config"]["shard"])[1] for s in shards}
    indices = sorted(tuple(s["config"]["shard"])[0] for s in shards)
    if len(counts) != 1 or indices != list(range(counts.pop())):
        raise LfidError("The shards do not cover every index 0..N-1 exactly once.")
    rows = {}
    for shard in shards:
        rows.update(shard["tasks"])
    config_fields = dict(first["config"], shard=(0, 1), tasks=first["config"]["tasks"])
    if config_fields["tasks"] is not None:
        config_fields["tasks"] = tuple(config_fields["tasks"])
    config = EvalConfig(**config_fields)
    return build_results(config, first["scorer"], rows, seconds=sum(s["seconds"] for s in shards),
                         needs=first["scorer_needs"])
