"""The wire protocol, and the worker's isolation from the main environment."""

from __future__ import annotations

import ast
import importlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lfid.sim import protocol
from lfid.sim.environment import venv_python

SIM_DIR = Path(protocol.__file__).parent
WORKER_FILES = tuple(SIM_DIR / name for name in
                     ("worker.py", "protocol.py", "frames.py", "task_dumps.py"))
WORKER_MAY_IMPORT = ({"numpy", "phyre", "protocol", "frames", "task_dumps"}
                     | set(sys.stdlib_module_names))


def test_message_round_trip():
    arrays = {"a": np.arange(12, dtype=np.float32).reshape(4, 3),
              "b": np.zeros((0, 256, 256), np.uint8), "c": np.array([True, False])}
    stream = io.BytesIO()
    protocol.write_message(stream, {"op": "x", "task_ids": ["00000:001"]}, arrays)
    protocol.write_message(stream, {"op": "y"})
    stream.seek(0)
    header, got = protocol.read_message(stream)
    assert header == {"op": "x", "task_ids": ["00000:001"]}
    for name, array in arrays.items():
        assert got[name].dtype == array.dtype
        np.testing.assert_array_equal(got[name], array)
    assert protocol.read_message(stream) == ({"op": "y"}, {})
    with pytest.raises(protocol.StreamClosed):
        protocol.read_message(stream)


def test_truncated_and_garbage_streams_raise():
    stream = io.BytesIO()
    protocol.write_message(stream, {"op": "x"}, {"a": np.ones(100)})
    data = stream.getvalue()
    with pytest.raises(protocol.StreamClosed):
        protocol.read_message(io.BytesIO(data[:-10]))
    with pytest.raises(protocol.ProtocolError):
        protocol.read_message(io.BytesIO(b"\x05\x00\x00\x00\x00\x00\x00\x00hello"))


def _header_of(stream: io.BytesIO) -> dict:
    """The JSON header of the next message, read without its arrays."""
    start = stream.tell()
    (length,) = protocol._LENGTH.unpack(stream.read(8))
    header = json.loads(stream.read(length))
    stream.seek(start)
    return header


def test_bulk_area_sends_in_place_copies_large_and_inlines_what_does_not_fit(tmp_path):
    path = tmp_path / "bulk.bin"
    protocol.BulkArea.create(path, 8 << 20)
    sender, receiver = protocol.BulkArea(path), protocol.BulkArea(path)
    rng = np.random.default_rng(0)
    start = 1 << 20
    sender.use([start, 4 << 20])  # the region the request named
    # Built in the region (as the worker's FrameWriter does), 64 KiB in: a
    # copy would start at the region's start.
    region = sender.reply_region()[1]
    in_place = region[1 << 16:(1 << 16) + (2 << 20)].reshape(32, 256, 256)
    in_place[:] = rng.integers(0, 7, in_place.shape, dtype=np.uint8)
    large = rng.standard_normal((1 << 20) // 8)  # 1 MiB: copied in after the frames
    small = np.arange(5, dtype=np.int32)
    stream = io.BytesIO()
    protocol.write_message(stream, {"id": 1}, {"frames": in_place, "large": large,
                                               "small": small}, bulk=sender)
    assert sender.reply_region() is None, "a region serves one reply"
    protocol.write_message(stream, {"id": 2}, {"big": np.ones(2 << 20, np.uint8)}, bulk=sender)
    sender.use([0, 1 << 20])
    protocol.write_message(stream, {"id": 3}, {"big": np.ones(2 << 20, np.uint8)}, bulk=sender)
    stream.seek(0)
    first = _header_of(stream)
    assert first["bulk"]["frames"] == [start + (1 << 16), "|u1", [32, 256, 256]]
    assert first["bulk"]["large"][0] >= start + (1 << 16) + in_place.nbytes  # not over them
    assert first["arrays"] == ["small"]
    header, got = protocol.read_message(stream, receiver)
    for name, array in {"frames": in_place, "large": large, "small": small}.items():
        assert got[name].dtype == array.dtype
        np.testing.assert_array_equal(got[name], array)
    assert receiver.offset_of(got["frames"]) == start + (1 << 16), "read in place, not copied"
    for request in (2, 3):  # no region, then one too small: through the pipe
        assert _header_of(stream)["arrays"] == ["big"]
        header, got = protocol.read_message(stream, receiver)
        assert header["id"] == request and (got["big"] == 1).all()
    with pytest.raises(protocol.ProtocolError):
        sender.use([7 << 20, 2 << 20])
    for area in (sender, receiver):
        area.close()


def test_frame_writer_builds_frames_in_the_region_and_moves_out_when_it_overflows(monkeypatch):
    from lfid.sim.frames import downsample

    monkeypatch.syspath_prepend(str(SIM_DIR))
    worker = importlib.import_module("worker")
    rng = np.random.default_rng(1)
    rollouts = [rng.integers(0, 7, (n, 256, 256), dtype=np.uint8) for n in (2, 1, 3)]
    expected = np.concatenate([downsample(r, 224) for r in rollouts])
    region = np.zeros(5 * 224 * 224 + 100, np.uint8)  # room for 5 frames of 224 px
    writer = worker.FrameWriter(224)
    for fits in (True, False):
        writer.reset(region)
        for rollout in rollouts[:2] if fits else rollouts:
            writer.add(rollout)
        frames = writer.frames()
        np.testing.assert_array_equal(frames, expected[:len(frames)])
        assert len(frames) == (3 if fits else 6)
        inside = frames.__array_interface__["data"][0] == region.__array_interface__["data"][0]
        assert inside == fits, "in the region while it fits, in the worker's own buffer after"


@pytest.mark.parametrize("path", WORKER_FILES, ids=lambda p: p.name)
def test_worker_side_imports_only_stdlib_numpy_phyre(path):
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[0])
    assert imported <= WORKER_MAY_IMPORT, imported - WORKER_MAY_IMPORT


def test_worker_side_compiles_and_runs_under_python39(sim_venv, tmp_path):
    python = str(venv_python(sim_venv))
    version = subprocess.run([python, "-c", "import sys; print(sys.version_info[:2])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    assert version == "(3, 9)"
    for path in WORKER_FILES:
        subprocess.run([python, "-c", "import ast, sys; ast.parse(open(sys.argv[1]).read(), "
                        "feature_version=(3, 9)); compile(open(sys.argv[1]).read(), sys.argv[1], "
                        "'exec')", str(path)], check=True)
    # Talk to a worker by hand: a hello, then an unknown op is an error reply.
    progress = tmp_path / "progress.bin"
    np.zeros(2, np.int64).tofile(progress)
    request = io.BytesIO()
    protocol.write_message(request, {"op": "hello", "id": 1})
    protocol.write_message(request, {"op": "nonsense", "id": 2})
    done = subprocess.run([python, "-s", str(SIM_DIR / "worker.py"), "--progress", str(progress)],
                          input=request.getvalue(), capture_output=True, timeout=60, check=True)
    replies = io.BytesIO(done.stdout)
    hello, _ = protocol.read_message(replies)
    assert hello["ok"] and hello["python"].startswith("3.9.") and hello["phyre"] == "0.2.2"
    error, _ = protocol.read_message(replies)
    assert not error["ok"] and "unknown op" in error["error"]


_SPLIT_CHECK = """
import json, sys
sys.path.insert(0, sys.argv[1])
import phyre
from task_dumps import TaskDumps

root, unwritable = sys.argv[2], sys.argv[3]
truth = phyre.loader.load_compiled_task_dict(["00000:000", "01000:000"])  # both dumps
ball = sorted(t for t in truth if t < "00100")
two = sorted(t for t in truth if t >= "01000")
ids = [ball[0], ball[len(ball) // 2], ball[-1], two[0], two[-1]]
same = lambda dumps, ids=ids: [phyre.simulator.serialize(dumps.get(t))
                               == phyre.simulator.serialize(truth[t]) for t in ids]
# What a writer killed between its write and its rename leaves behind.
import os, subprocess
dead = subprocess.Popen([sys.executable, "-c", "pass"])
dead.wait()
split_folder = TaskDumps(phyre, root).folder
os.makedirs(split_folder)
for pid in (dead.pid, os.getppid()):  # a dead writer's, and a live one's (the test's)
    (split_folder / ("00000.bin.%d.partial" % pid)).write_bytes(b"half")
first = same(TaskDumps(phyre, root))
plain = same(TaskDumps(phyre, unwritable), ids[3:])  # nowhere to write: the dump every time
real_loader, loads = phyre.loader.load_compiled_task_dict, []
def counting(task_ids, *args, **kwargs):
    loads.append(list(task_ids))
    return real_loader(task_ids, *args, **kwargs)
phyre.loader.load_compiled_task_dict = counting
lone = TaskDumps(phyre, unwritable)
for task_id in ("99999:000", "99999:000", "00000:999", "00000:999", "00000:000"):
    try:
        lone.get(task_id)
    except KeyError:
        pass
phyre.loader.load_compiled_task_dict = real_loader
def refuse(*args, **kwargs):
    raise AssertionError("a dump was loaded")
phyre.loader.load_compiled_task_dict = refuse  # what was split is read from the split alone
second = TaskDumps(phyre, root)
again = same(second)
try:
    second.get("00000:999")
    unknown = "no error"
except KeyError as error:
    unknown = str(error)
print(json.dumps({"first": first, "plain": plain, "again": again, "unknown": unknown,
                  "loads": loads, "known_after_unknown": "00000:000" in lone._tasks,
                  "live": os.getppid(),
                  "files": sorted(p.name for p in second.folder.iterdir())}))
"""


def test_tasks_split_by_template_equal_phyres_own(sim_venv, tmp_path):
    """The worker reads phyre's compiled tasks one template at a time, from a
    split it writes once (task_dumps.py): every task, of both tiers, equals
    what phyre's own loader gives, from the split as from the dump, and where
    the split cannot be written the dump is read instead (once per id that
    phyre does not have)."""
    unwritable = tmp_path / "a-file"
    unwritable.write_text("not a folder")
    done = subprocess.run([str(venv_python(sim_venv)), "-s", "-c", _SPLIT_CHECK, str(SIM_DIR),
                           str(tmp_path / "split"), str(unwritable)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["first"] == seen["again"] == [True] * 5 and seen["plain"] == [True] * 2
    assert "unknown task id '00000:999'" in seen["unknown"]
    # An id phyre refused is not looked up in a dump again, and its template's
    # other tasks still load.
    assert seen["loads"] == [["99999:000"], ["00000:999"], ["00000:000"]]
    assert seen["known_after_unknown"]
    assert {"00000.bin", "01000.bin"} <= set(seen["files"])
    # The dead writer's temporary file is removed; the live one's is kept.
    assert [name for name in seen["files"] if name.endswith(".partial")] == [
        f"00000.bin.{seen['live']}.partial"]
