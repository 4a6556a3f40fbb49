"""Simulator worker: the only program in lfid that imports ``phyre``.

It runs under the simulator venv's Python 3.9 (``lfid setup`` makes it), so it
must stay Python 3.9 syntax and import only the standard library, numpy, phyre
and its siblings ``protocol.py``, ``frames.py`` and ``task_dumps.py``; nothing
from the main environment. Frames are downsampled here when a request names a resolution.

It reads framed requests (see ``protocol.py``) on stdin and answers each on the
original stdout. Anything else that writes to fd 1 (phyre, native code) is sent
to stderr instead, so it cannot corrupt the protocol. Before each simulated pair
it writes (request id, pair index) into a small shared file, so that when the
worker dies the pool knows which pair it was simulating.

Usage: python worker.py --progress FILE [--bulk-file FILE]
"""

import argparse
import ctypes
import os
import signal
import sys
import traceback

import numpy as np

import frames as frame_ops
import protocol
from task_dumps import TaskDumps, template_of

phyre = None  # imported in main(), after stdout is protected

SCENE_SIZE = 256
# The first template of PHYRE's two_balls tier (lfid.phyre_b.FIRST_TEMPLATE):
# a task's template names its tier.
FIRST_TWO_BALLS_TEMPLATE = 100


def tier_of(task_id):
    return "two_balls" if int(template_of(task_id)) >= FIRST_TWO_BALLS_TEMPLATE else "ball"


class Worker(object):
    """Holds phyre state: the compiled tasks (read per template on first
    need, see ``task_dumps.py``) and one single-task ActionSimulator per task
    that a request has named."""

    def __init__(self, progress, bulk=None):
        self.progress = progress
        self._bulk = bulk
        self._tasks = TaskDumps(phyre)
        self._simulators = {}
        self._writers = {}  # size -> FrameWriter, reused from one reply to the next

    def _frame_writer(self, size):
        writer = self._writers.get(size)
        if writer is None:
            writer = self._writers[size] = FrameWriter(size)
        region = None if self._bulk is None else self._bulk.reply_region()
        writer.reset(None if region is None else region[1])
        return writer

    def _simulator(self, task_id):
        simulator = self._simulators.get(task_id)
        if simulator is None:
            task = self._tasks.get(task_id)
            simulator = phyre.action_simulator.ActionSimulator([task], tier_of(task_id))
            self._simulators[task_id] = simulator
        return simulator

    def _mark(self, request_id, index):
        self.progress[0] = request_id
        self.progress[1] = index

    # --- ops: each takes (request id, header, arrays) and returns (header, arrays)

    def op_hello(self, request_id, header, arrays):
        import importlib.metadata as metadata

        return {
            "python": "%d.%d.%d" % sys.version_info[:3],
            "phyre": metadata.version("phyre"),
            "numpy": np.__version__,
            "pid": os.getpid(),
        }, {}

    def op_fold(self, request_id, header, arrays):
        train, dev, test = phyre.get_fold(header["eval_setup"], int(header["fold"]))
        return {"train": list(train), "dev": list(dev), "test": list(test)}, {}

    def op_standard_actions(self, request_id, header, arrays):
        mapper = phyre.action_mappers.ACTION_MAPPERS[header.get("tier", "ball")]()
        rng = np.random.RandomState(int(header["seed"]))
        actions = [mapper.sample(rng=rng) for _ in range(int(header["count"]))]
        dims = len(mapper.DIMENSION_TYPES)
        return {}, {"actions": np.asarray(actions, dtype=np.float32).reshape(-1, dims)}

    def op_official_cache(self, request_id, header, arrays):
        """Statuses of the first ``count`` actions from phyre's own 100k cache
        file (never downloaded here): its action prefix and the tasks' rows."""
        cache = phyre.simulation_cache.SimulationCache(header["folder"])
        count = int(header["count"])
        missing = sorted(set(header["task_ids"]) - set(cache.task_ids))
        if missing:
            raise KeyError("task %s is not in phyre's cache at %s" % (missing[0], header["folder"]))
        statuses = np.stack([np.asarray(cache.load_simulation_states(t))[:count]
                             for t in header["task_ids"]]).astype(np.int8)
        return {}, {"actions": np.asarray(cache.action_array[:count], np.float32),
                    "statuses": statuses}

    def op_initial_scenes(self, request_id, header, arrays):
        scenes = np.zeros((len(header["task_ids"]), SCENE_SIZE, SCENE_SIZE), np.uint8)
        for i, task_id in enumerate(header["task_ids"]):
            self._mark(request_id, i)
            scenes[i] = self._simulator(task_id).initial_scenes[0]
        return {}, {"scenes": scenes}

    def op_statuses(self, request_id, header, arrays):
        task_ids, actions = header["task_ids"], arrays["actions"]
        statuses = np.zeros(len(task_ids), np.int8)
        for i, task_id in enumerate(task_ids):
            self._mark(request_id, i)
            simulation = self._simulator(task_id).simulate_action(
                0, actions[i], need_images=False)
            statuses[i] = int(simulation.status)
        return {}, {"statuses": statuses}

    def op_first_frames(self, request_id, header, arrays):
        # The fast path: one simulator step with images gives exactly
        # simulate_action(...).images[0] and the same validity verdict
        # (the 'occluded' flag), without simulating the whole rollout.
        task_ids, actions = header["task_ids"], arrays["actions"]
        writer = self._frame_writer(header.get("resolution") or SCENE_SIZE)
        valid = np.zeros(len(task_ids), np.bool_)
        for i, task_id in enumerate(task_ids):
            self._mark(request_id, i)
            simulator = self._simulator(task_id)
            user_input, is_valid = simulator._action_mapper.action_to_user_input(actions[i])
            images = None
            if is_valid:
                _, occluded, images, _ = phyre.simulator.magic_ponies(
                    simulator._serialized[0], user_input, steps=1, stride=1,
                    keep_space_around_bodies=simulator._action_mapper.KEEP_SPACE_AROUND_BODIES,
                    need_images=True)
                valid[i] = not occluded
            writer.add(images[:1] if valid[i] else None)
        return {}, {"frames": writer.frames(), "valid": valid}

    def op_rollouts(self, request_id, header, arrays):
        task_ids, actions = header["task_ids"], arrays["actions"]
        stride = int(header["stride"])
        max_frames = header.get("max_frames")
        writer = self._frame_writer(header.get("resolution") or SCENE_SIZE)
        statuses = np.zeros(len(task_ids), np.int8)
        lengths = np.zeros(len(task_ids), np.int32)
        truncate = bool(header.get("truncate")) and max_frames is not None
        # Unsolved runs last phyre's 1,000 steps; a truncated one only the
        # steps its frames need (4 frames at stride 60: 181).
        steps = ((int(max_frames) - 1) * stride + 1 if truncate
                 else phyre.simulator.DEFAULT_MAX_STEPS)
        for i, task_id in enumerate(task_ids):
            self._mark(request_id, i)
            is_valid, is_solved, images = self._rollout(task_id, actions[i], stride, steps)
            if not is_valid:
                continue  # status 0, no frames
            statuses[i] = 1 if is_solved else (protocol.UNKNOWN_STATUS if truncate else -1)
            if max_frames is not None:
                images = images[:int(max_frames)]
            writer.add(images)
            lengths[i] = len(images)
        return {}, {"statuses": statuses, "lengths": lengths, "frames": writer.frames()}

    def _rollout(self, task_id, action, stride, steps):
        """(is_valid, is_solved, images) of a run of at most ``steps`` steps,
        images uint8 (T, 256, 256) every ``stride`` steps from the first.

        The same calls as phyre's ``ActionSimulator.simulate_action`` (its
        ``_simulate_user_input``: the occlusion check, then the simulator
        binding), with a step limit: the physics is deterministic, so a
        truncated run's frames are the full run's first ones. The binding is
        called directly because phyre's wrapper copies its frames once more
        (``np.array``): the worker went from 0.90x to 0.96x the plain loop at
        256 px (docs/measurements.md); here the frames are copied once, into
        the reply (FrameWriter)."""
        simulator = self._simulator(task_id)
        user_input, is_valid = simulator._action_mapper.action_to_user_input(action)
        serialized = simulator._serialized[0]
        keep = simulator._keep_spaces
        if not is_valid or (not simulator._action_mapper.OCCLUSIONS_ALLOWED and
                            phyre.simulator.check_for_occlusions(
                                serialized, user_input, keep_space_around_bodies=keep)):
            return False, False, None
        is_solved, _, packed, _, _, _, _ = phyre.simulator_bindings.magic_ponies_general(
            serialized, phyre.simulator.serialize(user_input), keep, steps, stride, True, False)
        return True, bool(is_solved), packed.reshape(-1, SCENE_SIZE, SCENE_SIZE)


class FrameWriter(object):
    """Collects one reply's frames, downsampled to ``size`` as they come,
    straight into the reply's region of the bulk area where it has one.

    Why: a batched downsample of a whole chunk (24 rollouts, ~26 MB) runs each
    of its passes through main memory and allocates ~90 MB of fresh pages per
    chunk (fresh pages fault in at about 0.35 GB/s on the development VM, see
    recycle.py); and holding phyre's arrays for a whole chunk, to copy them
    into the reply at the end, left the worker at 0.85x the plain loop at
    256 px, against 0.90x for this (protocol.py). Here each rollout (or
    each block of BLOCK first frames) is downsampled, or at 256 px copied,
    while it is still in cache, into the reply's place in shared memory, so
    ``write_message`` sends its offset only. Where there is no bulk area or
    the frames outgrow it, they go on in a buffer this worker keeps from one
    reply to the next (its pages stay mapped), and through the pipe.
    """

    BLOCK = 16

    def __init__(self, size):
        self.size = size
        self._own = np.empty((0, size, size), np.uint8)  # grows, then is reused
        # First frames wait here (uint8 (BLOCK, 256, 256)) to be processed in blocks.
        self._staging = np.zeros((self.BLOCK, SCENE_SIZE, SCENE_SIZE), np.uint8)
        self.reset()

    def reset(self, region=None):
        """Start a new reply (the previous reply's frames are overwritten).

        region: a uint8 byte view to build the frames in (the bulk area's
            region for this reply), or None."""
        self._filled = 0
        self._staged = 0
        frame = self.size * self.size
        if region is not None and len(region) >= frame:
            count = len(region) // frame
            self._buffer = region[:count * frame].reshape(count, self.size, self.size)
        else:
            self._buffer = self._own

    def add(self, images):
        """images: uint8 (T, 256, 256), or None for an empty (invalid)
        first frame, which stays all zeros."""
        if images is None or len(images) == 1:  # a first frame: staged in blocks
            self._staging[self._staged] = 0 if images is None else images[0]
            self._staged += 1
            if self._staged == self.BLOCK:
                self._flush()
            return
        self._flush()
        self._put(images)

    def _flush(self):
        if self._staged:
            self._put(self._staging[:self._staged])
            self._staged = 0

    def _put(self, images):
        count = len(images)
        if self._filled + count > len(self._buffer):
            if len(self._own) < self._filled + count:
                self._own = np.empty((max(2 * len(self._own), self._filled + count),
                                      self.size, self.size), np.uint8)
            if self._buffer is not self._own:
                self._own[:self._filled] = self._buffer[:self._filled]
            self._buffer = self._own
        frame_ops.downsample(images, self.size, out=self._buffer[self._filled:self._filled + count])
        self._filled += count

    def frames(self):
        """The reply's frames, uint8 (N, size, size): a view of the bulk
        area's region or of the reused buffer, valid until the next reply
        starts (write_message sends or copies it before then)."""
        self._flush()
        return self._buffer[:self._filled]


def _die_with_parent():
    """Ask Linux to SIGKILL this worker when the pool's process dies, so that a
    killed pool never leaves simulators behind. A no-op elsewhere."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--progress", required=True)
    parser.add_argument("--bulk-file", default=None,
                        help="shared-memory file for large reply arrays (see protocol.py)")
    args = parser.parse_args()

    _die_with_parent()
    # Keep the real stdout for the protocol; send everything else to stderr.
    protocol_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    requests = sys.stdin.buffer

    global phyre
    import phyre as phyre_module

    phyre = phyre_module

    progress = np.memmap(args.progress, dtype=np.int64, mode="r+", shape=(2,))
    bulk = protocol.BulkArea(args.bulk_file) if args.bulk_file else None
    worker = Worker(progress, bulk)
    while True:
        try:
            header, arrays = protocol.read_message(requests)
        except protocol.StreamClosed:
            return 0
        op = header.get("op")
        request_id = int(header.get("id", 0))
        if op == "exit":
            protocol.write_message(protocol_out, {"id": request_id, "ok": True})
            return 0
        handler = getattr(worker, "op_" + str(op), None)
        try:
            if bulk is not None:  # where the pool wants this reply (write_message resets it)
                bulk.use(header.get("reply_at"))
            if handler is None:
                raise ValueError("unknown op %r" % (op,))
            reply, reply_arrays = handler(request_id, header, arrays)
            reply.update(id=request_id, ok=True)
        except Exception as error:  # reported to the pool, which raises it
            reply = {"id": request_id, "ok": False,
                     "error": "%s: %s" % (type(error).__name__, error),
                     "index": int(progress[1]), "traceback": traceback.format_exc()}
            reply_arrays = {}
        protocol.write_message(protocol_out, reply, reply_arrays, bulk=bulk)


if __name__ == "__main__":
    sys.exit(main())
