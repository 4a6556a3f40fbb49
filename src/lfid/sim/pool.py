"""SimulatorPool: PHYRE behind a process boundary, for the main environment.

The pool starts N worker processes under the simulator venv's Python 3.9 (see
``worker.py``) and talks to them over pipes (``protocol.py``). Every method
takes pairs: ``task_ids[i]`` goes with ``actions[i]``. A request is checked in
this process first (unknown task id, action outside [0,1]^3, wrong shape), then
cut into order-preserving chunks that go to whichever worker is idle, and the
answers are put back together in order.

A worker that dies (kill -9, segfault) or stays silent past ``timeout_s`` is
killed, restarted, and its chunk retried once; a second failure raises
SimulatorError naming the task and action the worker was simulating (each
worker writes its position into a small shared file before every pair).
Workers load tasks lazily, on first use. The pool is a context manager; its
workers are also stopped at interpreter exit and die with this process (Linux
parent-death signal), so no simulator is ever left behind.

The pool is not thread-safe: use one per thread.
"""

from __future__ import annotations

import atexit
import collections
import fcntl
import io
import itertools
import math
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError, SimulatorError
from lfid.paths import default_sim_venv
from lfid.phyre_b import (ACTION_DIMS, BALL, SCENE_SIZE, TIERS, check_tier, standard_actions,
                          task_ids_of, template_of, tier_of_tasks)
from lfid.sim import protocol
from lfid.sim.environment import require_sim_python, venv_python
from lfid.sim.recycle import ReplyBuffers, SharedReplies
from lfid.sim.simulator import FirstFrames, Rollouts  # noqa: F401  (the pool's results)

WORKER_SCRIPT = Path(__file__).with_name("worker.py")
# Chunk sizes per op: small enough to spread work over workers and to bound
# the reply size (a rollout is up to 17 frames of 64 KiB), large enough that
# the per-message cost vanishes next to simulation (~1.3 ms a pair).
MAX_CHUNK = {"statuses": 256, "first_frames": 128, "rollouts": 24, "initial_scenes": 64}
CHUNKS_PER_WORKER = 4
PIPELINE_DEPTH = 2
# Pipes of 1 MiB instead of Linux's 64 KiB: 16x fewer reads and context
# switches for frames (a 17-frame rollout is 1.1 MB).
PIPE_BYTES = 1 << 20
# Each request gets a region of its worker's bulk area as large as its reply
# can be (a rollouts chunk of 24 is at most 24 x 17 frames x 64 KiB = 27 MB);
# larger replies go through the pipe. The area holds a few replies that a
# consumer keeps (they are views of it); beyond that they are copied out, so
# that KEEP_FREE stays free for the requests in flight. tmpfs pages are
# allocated only where written.
REPLY_CAP = 32 << 20
BULK_AREA_BYTES = 8 * REPLY_CAP
KEEP_FREE = PIPELINE_DEPTH * REPLY_CAP
# phyre's steps per rollout (simulator.DEFAULT_MAX_STEPS): bounds a reply's frames.
MAX_STEPS = 1000
STATUS_NAMES = {-1: "unsolved", 0: "invalid", 1: "solved"}




@dataclass
class _Chunk:
    order: int
    start: int
    stop: int
    failures: int = 0


class _WorkerProcess:
    """One simulator worker process and its pipes."""

    _spawned = itertools.count()

    def __init__(self, python: Path, workdir: Path, slot: int, buffers: ReplyBuffers):
        # A fresh file per process: the old one may still be mapped.
        serial = next(self._spawned)
        self.progress_path = workdir / f"progress-{slot}-{serial}.bin"
        self.log_path = workdir / f"worker-{slot}.log"
        self.bulk_path = workdir / f"bulk-{slot}-{serial}.bin"
        np.zeros(2, np.int64).tofile(self.progress_path)
        protocol.BulkArea.create(self.bulk_path, BULK_AREA_BYTES)
        self.bulk = protocol.BulkArea(self.bulk_path)
        self.replies = SharedReplies(self.bulk, buffers, KEEP_FREE)
        self._regions: dict[int, list] = {}  # request id -> its reply's region
        self.progress = np.memmap(self.progress_path, dtype=np.int64, mode="r", shape=(2,))
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        env["PYTHONUNBUFFERED"] = "1"
        self._log = open(self.log_path, "ab")
        self.process = subprocess.Popen(
            [str(python), "-s", str(WORKER_SCRIPT), "--progress", str(self.progress_path),
             "--bulk-file", str(self.bulk_path)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
            bufsize=0, env=env, cwd=str(WORKER_SCRIPT.parent))
        # stdin buffered (whole writes), stdout raw (select() sees all unread bytes)
        self.stdin = io.BufferedWriter(self.process.stdin)
        for pipe in (self.process.stdin, self.process.stdout):
            try:
                fcntl.fcntl(pipe.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
            except (OSError, AttributeError):
                pass  # not Linux, or over /proc/sys/fs/pipe-max-size: keep the default
        self.stdout = self.process.stdout
        self.pid = self.process.pid
        self._exit_sent = False

    def fileno(self) -> int:
        return self.stdout.fileno()

    def send(self, header: dict, arrays: Optional[dict] = None, reply_bytes: int = 0) -> None:
        """Send a request; ``reply_bytes`` bounds its reply's large arrays,
        which then go to a region of the bulk area where one is free."""
        if protocol.BULK_BYTES <= reply_bytes <= REPLY_CAP:
            region = self.replies.reserve(reply_bytes)
            if region is not None:
                header = dict(header, reply_at=region)
                self._regions[header["id"]] = region
        protocol.write_message(self.stdin, header, arrays)

    def receive(self) -> tuple[dict, dict]:
        """The next reply; its large arrays view the bulk area (see SharedReplies)."""
        header, arrays = protocol.read_message(self.stdout, self.bulk)
        region = self._regions.pop(header.get("id"), None)
        if region is not None:
            arrays = self.replies.settle(region, arrays)
        return header, arrays

    def position(self, request_id: int) -> Optional[int]:
        """Index (within its chunk) of the pair the worker was last simulating
        for ``request_id``, or None where it had not started that request."""
        if int(self.progress[0]) != request_id:
            return None
        return int(self.progress[1])

    def log_tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self._close()

    def ask_to_exit(self) -> None:
        """Send the exit request without waiting (``stop`` waits)."""
        if self.process.poll() is None and not self._exit_sent:
            self._exit_sent = True
            try:
                self.send({"op": "exit", "id": -1})
            except (OSError, ValueError):
                self.process.kill()

    def stop(self, grace_s: float = 2.0) -> None:
        """Ask the worker to exit; kill it if it does not within ``grace_s``."""
        self.ask_to_exit()
        try:
            self.process.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
        self._close()

    def _close(self) -> None:
        for stream in (self.stdin, self.stdout, self._log, self.bulk):
            try:
                stream.close()
            except OSError:
                pass
        for path in (self.bulk_path, self.progress_path):
            path.unlink(missing_ok=True)
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass


def _shutdown(workers: dict, workdir: Path) -> None:
    """Stop every worker and remove the work directory (also run at exit)."""
    for worker in workers.values():  # all at once: each takes a while to exit
        worker.ask_to_exit()
    for worker in list(workers.values()):
        worker.stop()
    workers.clear()
    shutil.rmtree(workdir, ignore_errors=True)


def _make_workdir(needed_bytes: int) -> Path:
    """A private folder for progress files, logs and bulk arrays: in shared
    memory where it has ``needed_bytes`` free (a container's /dev/shm is
    often 64 MB, and writing past a full tmpfs through a mapping kills the
    process with SIGBUS), else in the temporary folder; named by this process
    id so that folders left by a killed process are found and removed by the
    next pool."""
    base = Path("/dev/shm")
    if not (base.is_dir() and os.access(base, os.W_OK)) or shutil.disk_usage(base).free < needed_bytes:
        base = Path(tempfile.gettempdir())
    for stale in base.glob("lfid-sim-*-*"):
        try:
            os.kill(int(stale.name.split("-")[2]), 0)
        except ProcessLookupError:
            shutil.rmtree(stale, ignore_errors=True)
        except (ValueError, PermissionError, IndexError):
            pass
    return Path(tempfile.mkdtemp(prefix=f"lfid-sim-{os.getpid()}-", dir=base))


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the OS tells)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class PairChecks:
    """What every simulator backend checks in this process before anything is
    sent (the local pool, the Ray pool): task ids against PHYRE-B's 2,500,
    actions in [0, 1]^3, one action per task id."""

    _known_tasks: Optional[frozenset] = None

    def templates(self, task_ids: Sequence[str]) -> list[str]:
        """The template id ('00000' .. '00024') of each task."""
        return [template_of(t) for t in self._check_task_ids(task_ids)]

    def known_task_ids(self) -> frozenset:
        """All task ids of PHYRE's ball and two_balls tiers (shipped with lfid)."""
        if self._known_tasks is None:
            self._known_tasks = frozenset(t for tier in TIERS for t in task_ids_of(tier))
        return self._known_tasks

    def _check_task_ids(self, task_ids) -> list[str]:
        if isinstance(task_ids, str):
            raise SimulatorError(
                f"task_ids must be a sequence of task ids, not the single string {task_ids!r}; "
                f"wrap it in a list.")
        task_ids = list(task_ids)
        known = self.known_task_ids()
        for i, task_id in enumerate(task_ids):
            if task_id not in known:
                raise SimulatorError(
                    f"Unknown task id {task_id!r} at index {i}; PHYRE ids look like '00000:001' "
                    f"(template:task; ball tier 00000-00024, two_balls 00100-00124), see "
                    f"lfid.phyre_b.task_ids_of().")
        return task_ids

    def _check_pairs(self, task_ids, actions) -> tuple[list[str], np.ndarray]:
        task_ids = self._check_task_ids(task_ids)
        try:
            tier = tier_of_tasks(task_ids)
        except LfidError as error:
            raise SimulatorError(str(error)) from None
        dims = ACTION_DIMS[tier]
        shape = f"(N, {dims})"
        try:
            actions = np.asarray(actions)
        except (TypeError, ValueError) as error:
            raise SimulatorError(f"actions must be an {shape} array of floats: {error}.")
        if actions.dtype not in (np.float32, np.float64):
            if not (np.issubdtype(actions.dtype, np.number) or actions.size == 0):
                raise SimulatorError(
                    f"actions must be an {shape} array of floats, got dtype {actions.dtype}.")
            actions = actions.astype(np.float64)
        if actions.ndim != 2 or actions.shape[1] != dims:
            balls = "x, y, radius" if tier == BALL else "x1, y1, r1, x2, y2, r2"
            raise SimulatorError(
                f"actions of {tier}-tier tasks must have shape {shape} ({balls} in [0, 1]), "
                f"got {actions.shape}.")
        if len(actions) != len(task_ids):
            raise SimulatorError(
                f"{len(task_ids)} task ids but {len(actions)} actions; pass one action per "
                f"task id (task_ids[i] goes with actions[i]).")
        outside = ~(np.isfinite(actions).all(axis=1)
                    & (actions >= 0).all(axis=1) & (actions <= 1).all(axis=1))
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise SimulatorError(
                f"Action {i} ({actions[i].tolist()}) is outside [0, 1]^{dims}; actions are "
                f"(x, y, radius) per ball, scaled to [0, 1].")
        return task_ids, np.ascontiguousarray(actions)


class SimulatorPool(PairChecks):
    """PHYRE's ball tier served by ``num_workers`` simulator processes.

    Args:
        num_workers: worker processes; default: the cores this process may use.
        venv: the simulator venv (default ``$LFID_SIM_VENV`` or the lfid home's).
        timeout_s: seconds a worker may take for one chunk before it counts as
            hung (killed, restarted, chunk retried once).
        require_record: False only while ``lfid setup`` verifies a fresh venv.
    """

    def __init__(self, num_workers: Optional[int] = None, venv: Optional[Path] = None,
                 timeout_s: float = 300.0,
                 require_record: bool = True):
        if num_workers is None:
            num_workers = usable_cores()
        if not isinstance(num_workers, int) or num_workers < 1:
            raise ValueError(f"num_workers must be a positive integer, got {num_workers!r}")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s!r}")
        self.num_workers = num_workers
        self.venv = (Path(venv) if venv is not None else default_sim_venv()).absolute()
        self.timeout_s = float(timeout_s)
        self._python = require_sim_python(self.venv) if require_record else venv_python(self.venv)
        if not self._python.exists():
            raise SimulatorError(f"No simulator interpreter at {self._python}; run `lfid setup`.")
        self._workdir = _make_workdir(num_workers * BULK_AREA_BYTES)
        self._workers: dict[int, _WorkerProcess] = {}  # slot -> worker
        # Large replies land in recycled memory (see recycle.py: fresh pages,
        # not the workers, bounded the pool at 256 px).
        self._buffers = ReplyBuffers()
        self._request_id = 0
        self._known_tasks: Optional[frozenset] = None
        self._closed = False
        self._finalizer = weakref.finalize(self, _shutdown, self._workers, self._workdir)
        atexit.register(self._finalizer)

    # --- lifecycle

    def __enter__(self) -> "SimulatorPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop all workers; the pool cannot be used afterwards."""
        self._closed = True
        self._finalizer()
        self._buffers.clear()

    def release(self) -> None:
        """Nothing to give back: the local workers hold no scheduler's
        resources (the Ray pool's actors do; see ``Simulator.release``)."""

    def worker_pids(self) -> list[int]:
        """Process ids of the running workers (started lazily)."""
        return [w.pid for w in self._workers.values() if w.process.poll() is None]

    # --- public API

    def versions(self) -> dict:
        """Versions the simulator environment reports: python, phyre, numpy."""
        header, _ = self._single({"op": "hello"})
        return {k: header[k] for k in ("python", "phyre", "numpy")}

    def statuses(self, task_ids: Sequence[str], actions) -> np.ndarray:
        """int8 (N,) statuses: -1 unsolved, 0 invalid, 1 solved."""
        task_ids, actions = self._check_pairs(task_ids, actions)
        parts = self._map("statuses", task_ids, actions, {})
        return _concat([p["statuses"] for p in parts], np.int8, (0,))

    def first_frames(self, task_ids: Sequence[str], actions,
                     resolution: Optional[int] = None) -> FirstFrames:
        """First frames with the red ball drawn in, equal to
        ``simulate_action(...).images[0]``, without simulating the rollout;
        downsampled in the workers (``lfid.sim.frames.downsample``) where
        ``resolution`` is given."""
        size = _check_resolution(resolution)
        task_ids, actions = self._check_pairs(task_ids, actions)
        parts = self._map("first_frames", task_ids, actions, {"resolution": size})
        return FirstFrames(
            frames=_concat([p["frames"] for p in parts], np.uint8, (0, size, size)),
            valid=_concat([p["valid"] for p in parts], np.bool_, (0,)))

    def rollouts(self, task_ids: Sequence[str], actions, stride: int = 60,
                 max_frames: Optional[int] = None,
                 resolution: Optional[int] = None, truncate: bool = False) -> Rollouts:
        """Statuses and frames every ``stride`` simulator steps (60 = 1 s),
        at most ``max_frames`` frames per rollout, downsampled in the workers
        where ``resolution`` is given.

        truncate: simulate only the steps that ``max_frames`` frames need
            (an unsolved run is 1,000 steps; 4 frames at stride 60 need 181):
            the same frames, but a status of UNKNOWN_STATUS (2) wherever the
            run had not solved the task by then."""
        size = _check_resolution(resolution)
        if not isinstance(stride, (int, np.integer)) or stride < 1:
            raise SimulatorError(f"stride must be a positive integer, got {stride!r}.")
        if max_frames is not None and (not isinstance(max_frames, (int, np.integer))
                                       or max_frames < 1):
            raise SimulatorError(
                f"max_frames must be a positive integer or None, got {max_frames!r}.")
        task_ids, actions = self._check_pairs(task_ids, actions)
        if truncate and max_frames is None:
            raise SimulatorError("truncate needs max_frames: the frames the steps are cut to.")
        extra = {"stride": int(stride), "resolution": size, "truncate": bool(truncate),
                 "max_frames": None if max_frames is None else int(max_frames)}
        statuses, frames = [], []
        for part in self._map("rollouts", task_ids, actions, extra):
            statuses.append(part["statuses"])
            frames.extend(np.split(part["frames"], np.cumsum(part["lengths"])[:-1]))
        return Rollouts(statuses=_concat(statuses, np.int8, (0,)), frames=frames)

    def initial_scenes(self, task_ids: Sequence[str]) -> np.ndarray:
        """uint8 (N, 256, 256) initial scenes (no ball), row 0 at the bottom."""
        task_ids = self._check_task_ids(task_ids)
        parts = self._map("initial_scenes", task_ids, None, {})
        return _concat([p["scenes"] for p in parts], np.uint8, (0, SCENE_SIZE, SCENE_SIZE))

    def phyre_fold(self, eval_setup: str, fold: int) -> dict:
        """phyre.get_fold computed in a worker (slow: prefer lfid.tasks.get_fold,
        which caches it): {'train': [...], 'dev': [...], 'test': [...]}."""
        header, _ = self._single({"op": "fold", "eval_setup": eval_setup, "fold": int(fold)})
        return {k: header[k] for k in ("train", "dev", "test")}

    def phyre_standard_actions(self, count: int, seed: int = 42, tier: str = BALL) -> np.ndarray:
        """The tier's standard action list as phyre itself samples it (float32
        (count, 3 or 6)); lfid.tasks.standard_actions computes the same list
        without phyre."""
        _, arrays = self._single({"op": "standard_actions", "count": int(count), "seed": seed,
                                  "tier": check_tier(tier)})
        return arrays["actions"]

    def phyre_official_cache(self, folder: Path, task_ids: Sequence[str],
                             count: int) -> tuple[np.ndarray, np.ndarray]:
        """From phyre's 100k simulation cache in ``folder`` (never downloaded):
        (float32 (count, 3) action prefix, int8 (len(task_ids), count) statuses)."""
        task_ids = self._check_task_ids(task_ids)
        _, arrays = self._single({"op": "official_cache", "folder": str(folder),
                                  "task_ids": task_ids, "count": int(count)})
        return arrays["actions"], arrays["statuses"]

    def verify_one_action(self) -> int:
        """Simulate one valid action on one task; returns its status (setup's check)."""
        task_id = sorted(self.known_task_ids())[0]
        return int(self.statuses([task_id], standard_actions(1))[0])

    # --- dispatch

    def _next_id(self) -> int:
        self._request_id += 1
        return self._request_id

    def _spawn(self, slot: int) -> _WorkerProcess:
        worker = _WorkerProcess(self._python, self._workdir, slot, self._buffers)
        self._workers[slot] = worker
        return worker

    def _ensure_workers(self) -> None:
        if self._closed:
            raise SimulatorError("This SimulatorPool is closed; make a new one.")
        fresh = [self._spawn(slot) for slot in range(self.num_workers)
                 if slot not in self._workers or self._workers[slot].process.poll() is not None]
        for worker in fresh:  # started side by side above; greet each
            self._handshake(worker)

    def _handshake(self, worker: _WorkerProcess) -> None:
        request_id = self._next_id()
        try:
            worker.send({"op": "hello", "id": request_id})
            header = self._await_reply(worker, request_id, time.monotonic() + self.timeout_s)
        except (OSError, protocol.ProtocolError, TimeoutError) as error:
            worker.kill()
            raise SimulatorError(
                f"A simulator worker failed to start ({error}); its log says: "
                f"{worker.log_tail() or 'nothing'}. Check the simulator environment with "
                f"`lfid setup`.") from None
        if not header[0].get("ok"):
            raise SimulatorError(f"A simulator worker failed to start: {header[0].get('error')}")

    def _await_reply(self, worker, request_id, deadline):
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no answer within {self.timeout_s:g} s")
            readable, _, _ = select.select([worker], [], [], remaining)
            if readable:
                header, arrays = worker.receive()
                if header.get("id") == request_id:
                    return header, arrays

    def _single(self, header: dict) -> tuple[dict, dict]:
        """Send one request to the first worker (with the same restart rule)."""
        self._ensure_workers()
        for attempt in range(2):
            worker = self._workers[0]
            request_id = self._next_id()
            try:
                worker.send(dict(header, id=request_id), reply_bytes=REPLY_CAP)
                reply, arrays = self._await_reply(worker, request_id,
                                                  time.monotonic() + self.timeout_s)
            except (OSError, protocol.ProtocolError, TimeoutError) as error:
                worker.kill()
                self._handshake(self._spawn(0))
                if attempt:
                    raise SimulatorError(
                        f"The simulator worker failed twice on {header['op']!r}: {error}.")
                continue
            if not reply.get("ok"):
                raise SimulatorError(f"The simulator failed on {header['op']!r}: {reply['error']}")
            return reply, arrays
        raise AssertionError("unreachable")

    def _map(self, op: str, task_ids: list[str], actions: Optional[np.ndarray],
             extra: dict) -> list[dict]:
        """Run ``op`` over all pairs in order-preserving chunks; returns the
        chunks' reply arrays in order.

        Each worker has up to PIPELINE_DEPTH chunks queued, so it starts the
        next chunk while this process still reads the previous answer.
        """
        n = len(task_ids)
        if n == 0:
            return []
        self._ensure_workers()
        pending = collections.deque(
            _Chunk(i, start, stop)
            for i, (start, stop) in enumerate(chunk_bounds(n, self.num_workers, MAX_CHUNK[op])))
        results: list[Optional[dict]] = [None] * len(pending)
        # slot -> queue of (chunk, request id) sent to that worker, oldest first;
        # the oldest is the one being simulated, and its deadline is in `deadlines`.
        queues: dict[int, collections.deque] = {slot: collections.deque() for slot in self._workers}
        deadlines: dict[int, float] = {}

        def send(slot: int, chunk: _Chunk) -> None:
            request_id = self._next_id()
            header = dict(extra, op=op, id=request_id, task_ids=task_ids[chunk.start:chunk.stop])
            arrays = {} if actions is None else {"actions": actions[chunk.start:chunk.stop]}
            if not queues[slot]:
                deadlines[slot] = time.monotonic() + self.timeout_s
            queues[slot].append((chunk, request_id))
            try:
                self._workers[slot].send(header, arrays,
                                         _reply_bytes(op, chunk.stop - chunk.start, extra))
            except OSError:
                pass  # a dead worker: the select below sees its EOF

        def describe(chunk: _Chunk, index: int) -> str:
            return (f"task {task_ids[index]!r}"
                    + ("" if actions is None else f" with action {actions[index].tolist()}"))

        def fail(slot: int, reason: str) -> None:
            chunk, request_id = queues[slot][0]
            worker = self._workers[slot]
            index = chunk.start + (worker.position(request_id) or 0)
            log = worker.log_tail()
            worker.kill()
            # The chunk being simulated counts a failure; the others queued
            # behind it go back untouched, all in their original order.
            pending.extendleft(reversed([c for c, _ in queues[slot]]))
            queues[slot].clear()
            chunk.failures += 1
            if chunk.failures == 1:
                try:
                    self._handshake(self._spawn(slot))
                    return
                except SimulatorError:
                    reason += ", and its replacement failed to start,"
            else:
                reason += " twice"
            self._abort(queues)
            raise SimulatorError(f"A simulator worker {reason} while simulating "
                                 f"{describe(chunk, index)}"
                                 + (f" (worker log: {log})" if log else "") + ".")

        try:
            while pending or any(queues.values()):
                for slot, queue in queues.items():
                    while pending and len(queue) < PIPELINE_DEPTH:
                        send(slot, pending.popleft())
                busy = [slot for slot, queue in queues.items() if queue]
                wait = max(0.0, min(deadlines[slot] for slot in busy) - time.monotonic())
                readable, _, _ = select.select([self._workers[s] for s in busy], [], [], wait)
                ready = {worker.pid for worker in readable}
                for slot in busy:
                    worker = self._workers[slot]
                    if worker.pid not in ready:
                        if time.monotonic() >= deadlines[slot]:
                            fail(slot, f"hung (no answer within {self.timeout_s:g} s)")
                        continue
                    try:
                        header, arrays = worker.receive()
                    except protocol.ProtocolError:
                        code = worker.process.poll()
                        fail(slot, "died" if code is None else f"died ({_describe_exit(code)})")
                        continue
                    chunk, request_id = queues[slot][0]
                    if header.get("id") != request_id:
                        continue  # a stale answer from an abandoned call
                    if not header.get("ok"):
                        index = chunk.start + int(header.get("index", 0))
                        self._abort(queues)
                        raise SimulatorError(
                            f"PHYRE failed on {describe(chunk, index)}: {header.get('error')}")
                    queues[slot].popleft()
                    deadlines[slot] = time.monotonic() + self.timeout_s
                    results[chunk.order] = arrays
        except KeyboardInterrupt:
            self._abort(queues)
            raise
        return results  # type: ignore[return-value]

    def _abort(self, queues: dict) -> None:
        """Kill workers that still owe answers to an abandoned call; they are
        restarted on the next request."""
        for slot, queue in queues.items():
            if queue:
                self._workers[slot].kill()
                queue.clear()


def _check_resolution(resolution: Optional[int]) -> int:
    if resolution is None:
        return SCENE_SIZE
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) \
            or not 1 <= resolution <= SCENE_SIZE:
        raise SimulatorError(f"resolution must be an integer from 1 to {SCENE_SIZE} or None, "
                             f"got {resolution!r}.")
    return int(resolution)


def _reply_bytes(op: str, pairs: int, extra: dict) -> int:
    """The most bytes of frames a reply of ``pairs`` pairs can hold."""
    size = extra.get("resolution") or SCENE_SIZE
    if op == "rollouts":
        frames = (MAX_STEPS - 1) // extra["stride"] + 1
        if extra.get("max_frames") is not None:
            frames = min(frames, extra["max_frames"])
        return pairs * frames * size * size
    if op == "first_frames":
        return pairs * size * size
    if op == "initial_scenes":
        return pairs * SCENE_SIZE * SCENE_SIZE
    return 0


def chunk_bounds(n: int, workers: int, cap: int) -> list[tuple[int, int]]:
    """(start, stop) of the chunks that ``n`` pairs are cut into, in order:
    chunks of ``cap`` pairs (fewer where n is small, so that each worker gets
    several), then ever smaller ones, each a share of the pairs left, so
    that the workers finish a call together. With equal chunks the last one
    kept one worker busy while the others waited: about a fifth of a
    200-pair call on 2 workers."""
    size = max(1, min(cap, math.ceil(n / (workers * CHUNKS_PER_WORKER))))
    bounds, start = [], 0
    while start < n:
        step = max(1, min(size, math.ceil((n - start) / (2 * workers))))
        bounds.append((start, start + step))
        start += step
    return bounds


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


def _concat(parts: list, dtype, empty_shape: tuple) -> np.ndarray:
    if not parts:
        return np.zeros(empty_shape, dtype)
    return np.concatenate(parts).astype(dtype, copy=False)
