"""Baseline for bench_simulator.py: a plain single-process phyre loop, run by
the simulator venv's Python 3.9. Reads {"task_ids", "actions", "repeats",
"resolution"} as JSON on stdin; prints {"statuses_s": ..., "rollouts_s": ...}
(best of repeats). Below 256 px each rollout's frames are downsampled with
lfid's own function, the work the pool's workers do before sending them."""

import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np
import phyre

_FRAMES = Path(__file__).resolve().parents[1] / "src" / "lfid" / "sim" / "frames.py"
_spec = importlib.util.spec_from_file_location("frames", _FRAMES)
frames = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(frames)


def main():
    request = json.load(sys.stdin)
    task_ids = request["task_ids"]
    actions = np.asarray(request["actions"], dtype=np.float32)
    unique = sorted(set(task_ids))
    simulator = phyre.initialize_simulator(unique, "ball")
    index = [unique.index(t) for t in task_ids]
    size = int(request.get("resolution") or 256)
    timings = {}
    for name, need_images in (("statuses_s", False), ("rollouts_s", True)):
        best = float("inf")
        for _ in range(request.get("repeats", 1)):
            started = time.perf_counter()
            for i, action in zip(index, actions):
                simulation = simulator.simulate_action(i, action, need_images=need_images,
                                                       stride=60)
                if need_images and size != 256 and simulation.images is not None:
                    frames.downsample(simulation.images.astype(np.uint8, copy=False), size)
            best = min(best, time.perf_counter() - started)
        timings[name] = best
    print(json.dumps(timings))


if __name__ == "__main__":
    main()
