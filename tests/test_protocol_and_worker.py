"""The wire protocol, and the worker's isolation from the main environment."""

from __future__ import annotations

import ast
import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lfid.sim import protocol
from lfid.sim.environment import venv_python

SIM_DIR = Path(protocol.__file__).parent
WORKER_FILES = (SIM_DIR / "worker.py", SIM_DIR / "protocol.py", SIM_DIR / "frames.py")
WORKER_MAY_IMPORT = {"numpy", "phyre", "protocol", "frames"} | set(sys.stdlib_module_names)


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
