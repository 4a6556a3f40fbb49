"""One experiment driver as its own process, for tests of several drivers on
one home: ``python experiment_driver.py HOME STATUS STEPS CHECKPOINT_EVERY``
runs a tiny experiment (RAND and one ViT cell) at a tiny scale and prints its
log, then the record's rows as one JSON line prefixed ``RECORD ``."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from lfid.experiment import RECORD, SCALES, experiment_from_dict, run_experiment
from lfid.experiment.options import ExperimentOptions
from lfid.paths import default_cache_dir
from lfid.sim.pool import SimulatorPool

# The tiny ViT as named (the drivers' test reads its run folder by family).
SCALE = replace(SCALES["cpu"], name="cpu", templates=("00000", "00002"), train_tasks=4,
                test_tasks=2, candidates=60, num_actions=200, test_samples=4,
                families="transformers")


def experiment(steps: int, checkpoint_every: int):
    return experiment_from_dict({
        "name": "drivers", "title": "Drivers", "setups": ["within"], "folds": [0],
        "cells": [
            {"id": "random", "label": "random", "scorer": "random", "published": "RAND"},
            {"id": "vit", "label": "ViT (LfI)", "published": "ViT", "model": "vit",
             "train": {"cpu": {"max_steps": steps, "batch_size": 8, "epochs": 1,
                               "log_every": 1, "checkpoint_every": checkpoint_every}}},
        ]}, "drivers.yaml")


def main() -> None:
    home, status, steps, every = Path(sys.argv[1]), Path(sys.argv[2]), *map(int, sys.argv[3:5])
    with SimulatorPool(num_workers=1) as pool:
        folder, stages = run_experiment(experiment(steps, every), SCALE, home, default_cache_dir(),
                                        pool, ExperimentOptions(progress=False, status_root=status),
                                        log=lambda line: print(line, flush=True))
    print("STAGES " + json.dumps(stages), flush=True)
    print("RECORD " + json.dumps(json.loads((folder / RECORD).read_text())["records"]),
          flush=True)


if __name__ == "__main__":
    main()
