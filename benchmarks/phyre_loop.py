"""Baseline for bench_simulator.py: a plain single-process phyre loop, run by
the simulator venv's Python 3.9. Reads {"task_ids", "actions", "repeats"} as
JSON on stdin; prints {"statuses_s": ..., "rollouts_s": ...} (best of repeats)."""

import json
import sys
import time

import numpy as np
import phyre


def main():
    request = json.load(sys.stdin)
    task_ids = request["task_ids"]
    actions = np.asarray(request["actions"], dtype=np.float32)
    unique = sorted(set(task_ids))
    simulator = phyre.initialize_simulator(unique, "ball")
    index = [unique.index(t) for t in task_ids]
    timings = {}
    for name, need_images in (("statuses_s", False), ("rollouts_s", True)):
        best = float("inf")
        for _ in range(request.get("repeats", 1)):
            started = time.perf_counter()
            for i, action in zip(index, actions):
                simulator.simulate_action(i, action, need_images=need_images, stride=60)
            best = min(best, time.perf_counter() - started)
        timings[name] = best
    print(json.dumps(timings))


if __name__ == "__main__":
    main()
