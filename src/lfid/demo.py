"""The CPU demo: the whole pipeline on a fixed subset of PHYRE-B.

It is the experiment ``configs/experiments/demo.yaml`` at the ``cpu`` scale:
on ``ball_within_template`` fold 0, the first 10 train + dev tasks and the
first 2 test tasks of each of the 25 templates (250 and 50). It builds the
status cache and the datasets, trains 3 seeds each of LfI (the ViT cell: the
pixel ResNet at the cpu scale) and GD on 8 simulator frames (the TimeSformer
cell: the video CNN) on 32 px frames, evaluates them and the random baseline
with the official protocol, and writes a report with the AUCCESS table, heat
maps and sample frames. Its artifacts live in the same store as the
experiments', so a second run reuses them (the cpu experiments train at
64 px, so they train their own).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

from lfid.report.samples import write_sample_grid
from lfid.experiment import RECORD, SCALES, Scale, load_experiment, run_experiment
from lfid.experiment.options import ExperimentOptions
from lfid.files import write_json_atomic
from lfid.report.experiments import ExperimentRecord, experiment_section, ordering_lines
from lfid.sim.pool import SimulatorPool, usable_cores

DEMO_EXPERIMENT, DEMO_SCALE = "demo", "cpu"


def demo_options(progress: bool = True, dry_run: bool = False,
                 train_processes: Optional[int] = None) -> ExperimentOptions:
    """The demo's run options: its trainings side by side in 2 processes
    where there are 2 cores or more (one thread each: its small models do
    not keep two threads busy, docs/measurements.md), else one after the other."""
    if train_processes is None:
        train_processes = min(2, usable_cores())
    return ExperimentOptions(progress=progress, dry_run=dry_run, train_processes=train_processes)


def run_demo(home: Path, cache_dir: Path, num_workers=None, dry_run: bool = False,
             progress: bool = True, log=print, scale: Optional[Scale] = None,
             train_processes: Optional[int] = None) -> Optional[Path]:
    """Run (or finish) the demo; returns the report's path (None in a dry run).
    scale: the demo's (``DEMO_SCALE``) unless given, e.g. with another family set.
    train_processes: trainings side by side (default: 2 where there are 2
    cores or more; its small models do not keep two threads busy)."""
    started = time.perf_counter()
    experiment, scale = load_experiment(DEMO_EXPERIMENT), scale or SCALES[DEMO_SCALE]
    options = demo_options(progress, dry_run, train_processes)
    with SimulatorPool(num_workers=num_workers) as pool:
        folder, stages = run_experiment(experiment, scale, Path(home), Path(cache_dir), pool,
                                        options, log=log)
    if dry_run:
        return None
    record = ExperimentRecord(folder / RECORD)
    trained = [r for r in record.records if r.train_data is not None]
    samples = folder / "samples.png"
    if not samples.exists():
        # A clip cell's data shows the rollouts too; an image cell's only first frames.
        clips = {c["id"] for c in record.experiment["cells"] if c.get("input") == "clip"}
        train_data = next((r.train_data for r in trained if r.cell in clips),
                          trained[0].train_data)
        write_sample_grid(Path(train_data), samples, rows=6)
    lines = ["# lfid CPU demo", "", "The ordering (AUCCESS, best first):", ""]
    lines += ordering_lines(record)
    sizes = sorted({r.resolution for r in trained if r.resolution})
    lines += ["", f"Small models at {' and '.join(map(str, sizes))} px from random init on a "
              "fixed subset of `ball_within_template` fold 0 (the CPU miniature's tasks: "
              "`lfid.experiment.SCALES[\"cpu\"]`), not the paper's pretrained models at "
              "224 px.", ""]
    lines += experiment_section(record, folder, ordering=False)
    lines += ["", "Sample frames of the training data (the first frame with the red ball, then "
              "1 s steps of the rollout; each row's title gives its task, action and label):", "", f"![samples]({samples.name})", ""]
    report = folder / "report.md"
    report.write_text("\n".join(lines))
    write_json_atomic(folder / "demo.json", {
        "seconds": round(time.perf_counter() - started, 1), "stages_run": len(stages),
        "auccess": {r.cell: r.eval["auccess"] for r in record.records if r.eval is not None}},
        indent=1)
    return report
