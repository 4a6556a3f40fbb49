"""The CPU demo: the whole pipeline on a fixed subset of PHYRE-B.

On ``ball_within_template`` fold 0, with the first ``train_per_template``
train tasks and the first ``test_per_template`` test tasks of each of the 25
templates, it builds the status cache and a CPU-preset dataset, trains the CPU
LfI ViT and the CPU GD TimeSformer (4 frames), evaluates them and the random
baseline with the official protocol, and writes a report with the AUCCESS
table, heat maps and sample frames. Every stage reuses what an earlier run
left, so a second run only re-reads results.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lfid.data.build import DataConfig, build_dataset
from lfid.data.cache import StatusCache, build_status_cache
from lfid.data.show import write_sample_grid
from lfid.evaluate import EvalConfig, RandomScorer, evaluate
from lfid.files import write_json_atomic
from lfid.report.heatmap import task_map, write_heatmaps
from lfid.scoring import ModelScorer
from lfid.sim.pool import SimulatorPool
from lfid.tasks import get_fold, group_by_template
from lfid.train import TrainConfig, train

EVAL_SETUP, FOLD = "ball_within_template", 0


@dataclass(frozen=True)
class DemoConfig:
    """The demo's fixed, documented scale."""

    train_per_template: int = 4
    test_per_template: int = 2
    num_actions: int = 1000      # status cache and dataset choice
    candidates: int = 1000       # scored per test task
    lfi_epochs: int = 15
    gd_epochs: int = 15
    gd_frames: int = 4
    heatmap_tasks: tuple = ("00000", "00002")


def _first_of_each_template(task_ids, count: int) -> tuple:
    return tuple(t for ids in group_by_template(task_ids).values() for t in ids[:count])


def run_demo(out_dir: Path, cache_dir: Path, config: DemoConfig = DemoConfig(),
             num_workers=None, log=print) -> Path:
    """Run (or finish) the demo; returns the report's path."""
    started = time.perf_counter()
    out_dir = Path(out_dir)
    with SimulatorPool(num_workers=num_workers, cache_dir=cache_dir) as pool:
        fold = get_fold(EVAL_SETUP, FOLD, cache_dir, pool)
        train_tasks = _first_of_each_template(fold.train, config.train_per_template)
        test_tasks = _first_of_each_template(fold.test, config.test_per_template)
        log(f"[1/5] status cache: {len(train_tasks)} train tasks x {config.num_actions} actions")
        cache = StatusCache(cache_dir / "status", config.num_actions, create=True,
                            phyre_version=pool.versions()["phyre"])
        build_status_cache(cache, train_tasks, pool)

        log("[2/5] dataset: up to 20 solved + 20 unsolved actions per task, 64 px, "
            f"{config.gd_frames} frames")
        data_dir = out_dir / "data-train"
        data_config = DataConfig(eval_setup=EVAL_SETUP, fold=FOLD, split="train",
                                 tasks=train_tasks, num_actions=config.num_actions,
                                 frames=config.gd_frames)
        build_dataset(data_config, data_dir, cache, pool, cache_dir)
        write_sample_grid(data_dir, out_dir / "samples.png", rows=6)

        log("[3/5] training the CPU ViT (LfI) and the CPU TimeSformer on simulator frames (GD)")
        lfi = TrainConfig(train_data=str(data_dir), model="vit", model_config={"preset": "cpu"},
                          epochs=config.lfi_epochs, batch_size=32, lr=1e-3, lr_min=1e-5)
        train(lfi, out_dir / "run-vit")
        gd = TrainConfig(train_data=str(data_dir), model="timesformer",
                         model_config={"preset": "cpu", "num_frames": config.gd_frames},
                         input="clip", num_frames=config.gd_frames, epochs=config.gd_epochs,
                         batch_size=32, lr=3e-4, lr_min=1e-5)
        train(gd, out_dir / "run-gd")

        log(f"[4/5] evaluating on {len(test_tasks)} test tasks x {config.candidates} candidates")
        eval_config = EvalConfig(eval_setup=EVAL_SETUP, fold=FOLD, candidates=config.candidates,
                                 tasks=test_tasks)
        results = {}
        for name, scorer in (("random", RandomScorer(seed=0)),
                             ("ViT (LfI)", ModelScorer(out_dir / "run-vit")),
                             (f"TimeSformer, {config.gd_frames} simulator frames (GD)",
                              ModelScorer(out_dir / "run-gd"))):
            folder = out_dir / "eval" / scorer.name.replace(":", "-")
            results[name] = evaluate(scorer, eval_config, pool, cache_dir, folder)

        log("[5/5] heat maps and report")
        heat = out_dir / "heatmaps.png"
        if not heat.exists():
            scorer = ModelScorer(out_dir / "run-vit")
            tasks = [next(t for t in test_tasks if t.startswith(p)) for p in config.heatmap_tasks]
            write_heatmaps([task_map(t, pool, scorer) for t in tasks], heat)
    report = write_report(out_dir, config, results, len(train_tasks), len(test_tasks))
    write_json_atomic(out_dir / "demo.json", {"config": asdict(config),
                                              "seconds": round(time.perf_counter() - started, 1),
                                              "auccess": {k: v["auccess"] for k, v in results.items()}},
                      indent=1)
    return report


def write_report(out_dir: Path, config: DemoConfig, results: dict, train_tasks: int,
                 test_tasks: int) -> Path:
    lines = ["# lfid CPU demo", "",
             f"`{EVAL_SETUP}` fold {FOLD}: trained on the first {config.train_per_template} "
             f"train tasks of each template ({train_tasks} tasks), evaluated with the official "
             f"protocol on the first {config.test_per_template} test tasks of each template "
             f"({test_tasks} tasks), {config.candidates} candidates per task. Tiny models at "
             f"64 px, random init: a pipeline check at CPU scale, not the paper's numbers.", "",
             "| scorer | AUCCESS | solved | attempts simulated per task |", "|---|---|---|---|"]
    for name, result in results.items():
        lines.append(f"| {name} | {result['auccess']:.2f} | {result['solved']}/{result['num_tasks']}"
                     f" | {result['simulations_per_task']:.1f} |")
    lines += ["", "Heat maps (solving actions beside those the ViT rates above 0.8):", "",
              "![heat maps](heatmaps.png)", "", "Sample frames of the training data:", "",
              "![samples](samples.png)", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
