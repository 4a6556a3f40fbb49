"""The peers' way of loading a sample, for bench_data.py: re-simulate the
action in __getitem__, take the first frame, palette it, resize nearest.
Runs under the simulator venv's Python 3.9. Reads {"task_ids", "actions",
"resolution", "batch"} on stdin; prints {"seconds": ...} for all samples."""

import json
import sys
import time

import numpy as np
import phyre


def main():
    request = json.load(sys.stdin)
    task_ids, actions = request["task_ids"], np.asarray(request["actions"], np.float32)
    unique = sorted(set(task_ids))
    simulator = phyre.initialize_simulator(unique, "ball")
    palette = phyre.vis.WAD_COLORS.astype(np.float32) / 255.0
    size = request["resolution"]
    rows = (np.arange(size) * 256 // size).astype(int)

    def getitem(i):
        simulation = simulator.simulate_action(unique.index(task_ids[i]), actions[i],
                                               need_images=True, stride=60)
        frame = simulation.images[0][np.ix_(rows, rows)]
        return palette[frame].transpose(2, 0, 1)

    started = time.perf_counter()
    batch = []
    for i in range(len(task_ids)):
        batch.append(getitem(i))
        if len(batch) == request["batch"]:
            np.stack(batch)
            batch = []
    print(json.dumps({"seconds": time.perf_counter() - started}))


if __name__ == "__main__":
    main()
