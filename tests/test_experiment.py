"""Experiment files and the runner: one tiny cell end to end on the real
simulator, a rerun that does no work, and the report from stored records."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

import lfid.cli
from lfid.data.codec import PLANNING_RATIO
from lfid.errors import LfidError
from lfid.experiment import (RECORD, SCALES, STAGE_TIMES, ExperimentOptions, experiment_folder,
                             experiment_from_dict, experiments_folder, load_experiment,
                             plan_experiment, run_experiment)
from lfid.report.experiments import write_report
from pool_calls import PoolCalls

# The runner's tests train the tiny ViT as named; the end-to-end test runs the
# cpu scale's own family set (the pixel ResNet for the ViT cell).
TINY_SCALE = replace(SCALES["cpu"], name="cpu", templates=("00000", "00002"), train_tasks=4,
                     test_tasks=2, candidates=60, num_actions=200, test_samples=4,
                     heatmap_actions=300, families="transformers")
TINY = {
    "name": "tiny", "title": "Tiny", "question": "Does the runner chain every stage?",
    "setups": ["within"], "folds": [0],
    "cells": [
        {"id": "random", "label": "random", "scorer": "random", "published": "RAND"},
        {"id": "vit", "label": "ViT (LfI)", "published": "ViT", "model": "vit", "heatmaps": True,
         "train": {"cpu": {"max_steps": 4, "batch_size": 8, "epochs": 1, "log_every": 1}}},
    ],
}


def tiny_record_here(pool, cache_dir, home: Path) -> Path:
    """The tiny experiment run here, training on as many threads as a job of
    TINY_SCALE's resources does elsewhere (so the float sums agree); its
    experiment folder. The reference for the executors that send jobs away."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(TINY_SCALE.train_resources.cpus)
    try:
        folder, _ = run_experiment(experiment_from_dict(TINY, "tiny.yaml"), TINY_SCALE, home,
                                   cache_dir, pool,
                                   ExperimentOptions(progress=False, status_root=home / "status"),
                                   log=lambda _: None)
    finally:
        torch.set_num_threads(threads)
    return folder


def record_essentials(folder: Path) -> dict:
    """Per cell of a record: AUCCESS, per-template AUCCESS, test losses and
    training tasks, what two executors of one plan must agree on."""
    rows = json.loads((folder / RECORD).read_text())["records"]
    return {r["cell"]: (r["eval"]["auccess"], r["eval"]["per_template"], r.get("test"),
                        r.get("train_tasks")) for r in rows}


def test_the_tuning_file_loads_and_publishes_nothing():
    cells = load_experiment("tune-cpu").cells
    assert [c.id for c in cells] == ["random", "vit-before", "vit-all-actions", "vit", "gd4"]
    assert cells[1].data == {"cpu": {"positives": 20, "negatives": 20, "near_solved": 0}}


def test_the_fold_check_runs_lfi_and_gd8_on_a_fold_the_recipe_was_not_tuned_on():
    experiment = load_experiment("check-fold1")
    assert tuple(experiment.folds) == (1,) and tuple(experiment.setups) == ("ball_within_template",)
    seeds = {}
    for cell in experiment.cells:
        seeds.setdefault(cell.group or cell.id, []).append(cell.seed)
    assert seeds == {"random": [0], "vit": [0, 1, 2], "gd-nf8": [0, 1, 2]}


@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3", "exp4", "exp5", "demo", "check-fold1",
                                  "tiers", "mini32"])
def test_every_experiment_file_loads_and_names_published_rows(name):
    experiment = load_experiment(name)
    assert experiment.cells and experiment.setups
    # Beyond the paper, nothing published to set beside them: exp5's rungs, and
    # exp4's action drawn as pixels into the DQN's trunk (its FiLM partner is
    # PHYRE's DQN row) and the ViT on RPIN's action counts; MEM and PHYRE's
    # online agents (MEM-O, DQN-O), which the paper's tables do not list.
    beyond = {"pixel-resnet", "vit-rpin", "mem", "mem-o", "dqn-o"}
    assert all(c.published or c.model == "predrnn" or c.degrade or (c.group or c.id) in beyond
               for c in experiment.cells)


def test_the_small_miniature_shares_the_demos_runs_within_fold_0(tmp_path):
    """mini32's LfI and GD-8 cells train the demo's models on within fold 0
    (the same configs but for the test samples, which the demo leaves out and
    training does not read), and it adds PHYRE's DQN, GD on 1, 2 and 4
    frames and AD, 3 seeds each; like the demo it is written for the cpu
    scale alone."""
    mini, demo = load_experiment("mini32"), load_experiment("demo")
    seeds = {}
    for cell in mini.cells:
        seeds.setdefault(cell.group or cell.id, []).append(cell.seed)
    assert seeds == {"random": [0], "vit": [0, 1, 2], "dqn": [0, 1, 2], "gd-nf1": [0, 1, 2],
                     "gd-nf2": [0, 1, 2], "gd-nf4": [0, 1, 2], "gd-nf8": [0, 1, 2],
                     "predrnn": [0, 1, 2],
                     "ad-serial": [0, 1, 2], "ad-parallel": [0, 1, 2]}
    runs = [{json.dumps(replace(s.config, test_data=None).identity(), sort_keys=True)
             for s in plan_experiment(e, SCALES["cpu"], tmp_path, tmp_path / "s",
                                      ("ball_within_template",), (0,)).stages.values()
             if s.kind == "train"} for e in (mini, demo)]
    assert len(runs[1]) == 6 and runs[1] <= runs[0]
    # Its DQN is phyre-agents' (the cpu scale's 64 px recipe): the same runs.
    dqn_runs = [sorted(s.name for s in plan_experiment(
        e, SCALES["cpu"], tmp_path, tmp_path / "s", ("ball_within_template", "ball_cross_template"),
        (0, 1)).stages.values() if s.kind == "train" and s.name.startswith("dqn-"))
        for e in (mini, load_experiment("phyre-agents"))]
    assert len(dqn_runs[0]) == 12 and dqn_runs[0] == dqn_runs[1]
    with pytest.raises(LfidError, match=r"^mini32 is written for the cpu scale .* --scale cpu\.$"):
        plan_experiment(mini, SCALES["paper"], tmp_path, tmp_path / "s")


def test_a_cells_bad_model_option_is_refused_before_anything_runs(tmp_path):
    """The plan checks each cell's model config against its family's schema:
    a misspelt option is one sentence naming the cell, not a training job
    that fails after the stages before it (an AD cell's image_size was)."""
    bad = {**TINY, "cells": [TINY["cells"][0], {**TINY["cells"][1],
                                                 "model_config": {"image_sise": 32}}]}
    with pytest.raises(LfidError, match=r"^cell vit's model config: 'image_sise' is not an "
                                        r"option of vit"):
        plan_experiment(experiment_from_dict(bad, "bad.yaml"), TINY_SCALE, tmp_path,
                        tmp_path / "status")
    ad = load_experiment("mini32")  # its AD cells take image_size
    plan_experiment(ad, SCALES["cpu"], tmp_path, tmp_path / "status", ("ball_within_template",),
                    (0,))


def test_the_tiers_file_runs_both_tiers_with_every_family():
    experiment = load_experiment("tiers")
    assert experiment.setups == ("ball_within_template", "two_balls_within_template",
                                 "ball_cross_template", "two_balls_cross_template")
    firsts = [c for c in experiment.cells if c.id == c.group or not c.group]
    assert [c.scorer or c.model for c in firsts] == [
        "random", "mem", "dqn", "mem", "dqn", "vit", "timesformer"]
    for family in ("dqn", "dqn-o", "vit", "gd-nf4"):
        assert [c.seed for c in experiment.cells if c.group == family] == [0, 1, 2], family


def test_experiment_files_cover_the_paper():
    names = sorted(p.stem for p in experiments_folder().glob("*.yaml"))
    assert [n for n in names if n.startswith("exp")] == [
        "exp1-vit-vs-lfd", "exp2-gd-frames", "exp3-ad", "exp4-lfi-models",
        "exp5-dynamics-accuracy"]
    exp2 = load_experiment("exp2")
    clips = [c for c in exp2.cells if c.model == "timesformer"]
    assert [c.num_frames for c in clips if c.id == c.group or not c.group] == [1, 2, 4, 8]
    assert [c.seed for c in clips if c.group == "gd-nf8"] == [0, 1, 2], "GD-8 runs 3 seeds"
    exp3 = {c.id: c for c in load_experiment("exp3").cells}
    assert exp3["ad-serial"].predictor_from == "predrnn"
    assert exp3["ad-serial"].model_config == {"freeze_predictor": True}
    assert not exp3["ad-parallel"].model_config.get("freeze_predictor")


@pytest.mark.parametrize("change, message", [
    ({"cells": [{"id": "a", "label": "a"}]}, "exactly one of scorer"),
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"setups": ["sideways"]}, "unknown setup"),
    ({"cells": [{"id": "a", "label": "a", "model": "vit", "train": {"cpu": {"lrr": 1}}}]},
     "'lrr' is not a training option"),
    ({"cells": [{"id": "a", "label": "a", "model": "vit", "data": {"cpu": {"frames": 2}}}]},
     "'frames' is not a data option"),
    ({"cells": [{"id": "a", "label": "a", "model": "ad", "predictor_from": "b"}]},
     "must be an earlier cell"),
    ({"cells": [{"id": "a", "label": "a", "scorer": "random", "published": "Oracle"}]},
     "no published row"),
])
def test_bad_experiment_files_fail_with_one_sentence(change, message):
    with pytest.raises(LfidError, match=message):
        experiment_from_dict({**TINY, **change}, "tiny.yaml")


def test_unknown_experiment_name_lists_the_files():
    with pytest.raises(LfidError, match="exp1-vit-vs-lfd"):
        load_experiment("exp9")


def test_tiny_experiment_end_to_end_rerun_and_report(tmp_path, pool, cache_dir, monkeypatch):
    experiment = experiment_from_dict(TINY, "tiny.yaml")
    monkeypatch.chdir(tmp_path)
    home = Path("home")  # relative, as LFID_HOME=.lfid gives it
    status = tmp_path / "status"
    log = []
    scale = replace(TINY_SCALE, families=SCALES["cpu"].families)
    folder, stages = run_experiment(experiment, scale, home, cache_dir, pool,
                                    ExperimentOptions(progress=False, status_root=status),
                                    log=log.append)
    kinds = [s for s, _ in stages]
    assert kinds.count("build data") == 2 and kinds.count("train") == 1
    assert kinds.count("evaluate") == 2 and kinds.count("draw heat maps") == 1
    # Each stage run appends its wall time; the last line sums them by kind.
    timed = [json.loads(line) for line in (folder / STAGE_TIMES).read_text().splitlines()]
    assert [(t["kind"], t["name"]) for t in timed] == stages
    assert all(t["seconds"] >= 0 for t in timed) and any(t["seconds"] > 0 for t in timed)
    assert "; train " in log[-1] and "; evaluate " in log[-1]
    record = json.loads((folder / RECORD).read_text())
    rows = {r["cell"]: r for r in record["records"]}
    assert set(rows) == {"random", "vit"}
    for row in rows.values():
        # Absolute: a relative path in a record is read as an archive's (lfid archive).
        assert Path(row["eval"]["folder"]).is_absolute()
        assert row["eval"]["num_tasks"] == 2 and row["eval"]["candidates"] == 60
        assert set(row["eval"]["per_template"]) == {"00000", "00002"}
    # RAND replayed by hand: the standard order on the real statuses of the test tasks.
    from lfid.metrics import TaskRecord, auccess
    from lfid.tasks import standard_actions
    from replay import walk

    test_tasks = sorted(json.loads((tmp_path / rows["random"]["eval"]["folder"] / "results.json")
                                   .read_text())["tasks"])
    statuses = [pool.statuses([t] * 60, standard_actions(60)) for t in test_tasks]
    assert rows["random"]["eval"]["auccess"] == pytest.approx(
        auccess([TaskRecord(*walk(s)) for s in statuses]))
    vit = rows["vit"]
    assert vit["train_tasks"] == 4 and vit["resolution"] == 64
    manifest = json.loads((tmp_path / vit["train_data"] / "manifest.json").read_text())
    assert manifest["config"]["split"] == "train+dev"  # the papers' 80 % of tasks
    assert set(vit["test"]) >= {"bce", "accuracy"}  # test losses come from the test dataset
    for path in (vit["run"] + "/checkpoints/last.pt", vit["run"] + "/summary.json",
                 vit["eval"]["folder"] + "/results.json", vit["heatmaps"]):
        assert (tmp_path / path).exists()
    results = json.loads((tmp_path / vit["eval"]["folder"] / "results.json").read_text())
    assert results["auccess"] == vit["eval"]["auccess"]

    before = {p: p.stat().st_mtime_ns for p in (home / "store").rglob("*") if p.is_file()}
    again, stages = run_experiment(experiment, scale, home, cache_dir, pool,
                                   ExperimentOptions(progress=False, status_root=status),
                                   log=log.append)
    assert again == folder and stages == []
    assert len((folder / STAGE_TIMES).read_text().splitlines()) == len(timed)  # nothing ran
    after = {p: p.stat().st_mtime_ns for p in (home / "store").rglob("*") if p.is_file()}
    assert after == before  # nothing in the store was rewritten

    # The report needs the record alone (and the heat map it points at, if any).
    shutil.rmtree(home / "store")
    report = write_report([folder / RECORD], tmp_path / "report" / "report.md")
    text = report.read_text()
    # The cpu scale trains the pixel ResNet for the ViT cell, and says so.
    assert ("| pixel ResNet (LfI) | " + f"{vit['eval']['auccess']:.2f}" + " (1 of 10 folds) | 84.16 ± 0.30 (paper" in text)
    assert "Model families: the `cnn` set" in text
    assert "RAND is PHYRE's RandomAgent" in text
    assert "| random | " in text and "13.70 ± 0.50" in text
    assert "Per-template AUCCESS, within" in text and "| 00002 |" in text
    assert "preset `cpu`" in text and "4 train tasks" in text and "2 test tasks x 60" in text


def test_tuning_trains_on_train_and_tests_on_dev_never_on_test(tmp_path, pool, cache_dir):
    """--tune: the cells train on the fold's train split and are tested on its
    dev split; no test task is simulated, cached or evaluated; cell data
    overrides reach the training set but not the test set."""
    from lfid.tasks import get_fold

    cells = [TINY["cells"][0], {**TINY["cells"][1], "heatmaps": False,
                                "data": {"cpu": {"near_solved": 5, "near_sigma": 0.02}}}]
    experiment = experiment_from_dict({**TINY, "cells": cells}, "tiny.yaml")
    home, status = tmp_path / "home", tmp_path / "status"
    folder, _ = run_experiment(experiment, TINY_SCALE, home, cache_dir, pool,
                               ExperimentOptions(progress=False, status_root=status, holdout="dev"),
                               log=lambda line: None)
    assert folder == experiment_folder(home, experiment, TINY_SCALE, "dev")
    assert folder.name == "tiny-cpu-dev"
    record = json.loads((folder / RECORD).read_text())
    assert record["tested_on"] == "dev"
    split = get_fold("ball_within_template", 0)
    rows = {r["cell"]: r for r in record["records"]}
    for row in rows.values():
        results = json.loads((tmp_path / row["eval"]["folder"] / "results.json").read_text())
        assert results["split"] == "dev" and set(results["tasks"]) <= set(split.dev)
    train = json.loads((tmp_path / rows["vit"]["train_data"] / "manifest.json").read_text())
    assert set(train["tasks"]) <= set(split.train) and train["config"]["near_solved"] == 5
    test_data = json.loads((tmp_path / json.loads((tmp_path / rows["vit"]["run"] / "config.json")
                                                 .read_text())["test_data"] / "manifest.json")
                           .read_text())
    assert set(test_data["tasks"]) <= set(split.dev) and "near_solved" not in test_data["config"]
    cached = {p.name for p in (status / "actions-200" / "tasks").iterdir()}
    assert not any(t.replace(":", "-") in name for t in split.test for name in cached)
    assert "A tuning run (`--tune`)" in write_report([folder / RECORD], tmp_path / "r.md").read_text()


def test_a_cell_with_seeds_runs_once_per_seed_and_reports_the_spread(tmp_path, pool, cache_dir):
    vit = {**TINY["cells"][1], "heatmaps": True, "seeds": [0, 3]}
    experiment = experiment_from_dict({**TINY, "cells": [TINY["cells"][0], vit]}, "tiny.yaml")
    assert [(c.id, c.seed, c.group, c.heatmaps) for c in experiment.cells[1:]] == [
        ("vit", 0, "vit", True), ("vit-s3", 3, "vit", False)]
    home = tmp_path / "home"
    reached = PoolCalls(pool)
    folder, stages = run_experiment(experiment, TINY_SCALE, home, cache_dir, reached,
                                    ExperimentOptions(progress=False,
                                                      status_root=tmp_path / "status"),
                                    log=lambda line: None)
    assert [s for s, _ in stages].count("train") == 2
    # The second seed's evaluation read the first's scoring inputs from memory
    # (lfid.sim.remembering): no first frames were made twice.
    frames = [key for key in reached.keys if key[0] == "first_frames"]
    assert len(frames) == len(set(frames)) and frames
    record = json.loads((folder / RECORD).read_text())
    rows = {r["cell"]: r for r in record["records"]}
    assert rows["vit"]["run"] != rows["vit-s3"]["run"]
    configs = [json.loads((tmp_path / rows[c]["run"] / "config.json").read_text())
               for c in ("vit", "vit-s3")]
    assert [c["seed"] for c in configs] == [0, 3]
    values = [rows[c]["eval"]["auccess"] for c in ("vit", "vit-s3")]
    import numpy as np

    text = write_report([folder / RECORD], tmp_path / "r.md").read_text()
    assert (f"| ViT (LfI) | {np.mean(values):.2f} ± {np.std(values, ddof=1):.2f} "
            f"(2 seeds, 1 of 10 folds) |") in text
    assert sum(line.startswith("| ViT (LfI) |") for line in text.splitlines()) == 1
    assert text.count("Heat maps, ViT (LfI)") == 1


@pytest.mark.parametrize("seeds", [[1, 1], [-1], ["a"], 3, 0, [[1]], "01"])
def test_bad_seeds_fail_with_one_sentence(seeds):
    with pytest.raises(LfidError, match="seeds must be a list"):
        experiment_from_dict({**TINY, "cells": [{**TINY["cells"][1], "seeds": seeds}]}, "t.yaml")


def test_a_dry_run_plans_simulations_samples_and_bytes(tmp_path, pool, cache_dir):
    """The tiny experiment planned from scratch: status caches of 4 train +
    dev tasks x 200 actions and 2 test tasks x 60 (the candidates), those
    lfid ships at the check of a sample (lfid.data.shipped), datasets at
    their per-task caps, and evaluations of 2 tasks x 60 candidates."""
    from lfid.data.cache import VERIFY_SAMPLE
    from lfid.data.shipped import shipped_task_ids
    from lfid.experiment import fold_tasks

    def cache_cost(tasks, actions):
        shipped = [t for t in tasks if t in shipped_task_ids(actions)]
        return (len(tasks) - len(shipped)) * actions + min(VERIFY_SAMPLE, len(shipped) * actions)

    train_tasks, test_tasks = fold_tasks(TINY_SCALE, "ball_within_template", 0)
    assert (len(train_tasks), len(test_tasks)) == (4, 2)
    statuses = cache_cost(train_tasks, 200) + cache_cost(test_tasks, 60)
    assert statuses < 4 * 200 + 2 * 60  # these tasks are shipped
    experiment = experiment_from_dict(TINY, "tiny.yaml")
    lines = []
    _, stages = run_experiment(experiment, TINY_SCALE, tmp_path / "home", cache_dir, pool,
                               ExperimentOptions(progress=False, dry_run=True,
                                                 status_root=tmp_path / "status"),
                               log=lines.append)
    rows = {line.split("  ")[1].strip(): line.split()[-5:] for line in lines
            if line.startswith("  ") and line.split()[-1].replace(".", "").isdigit()}
    number = lambda text: int(text.replace(",", ""))  # noqa: E731
    cache, data, evaluation, total = (rows[k] for k in (
        "build the status cache", "build data", "evaluate", "total"))
    assert number(cache[0]) == statuses
    described = [line for line in lines if line.startswith("  would build the status cache: ")]
    assert [line.split(": ", 1)[1].split(" (")[0] for line in described] == [
        "4 train+dev tasks x 200 actions", "2 test tasks x 60 actions"]
    assert f"({cache_cost(train_tasks, 200):,} simulations, the shipped statuses' check " \
        "included" in described[0]
    # cpu-lfi's caps: every one of the 200 actions and 100 near-solved draws per
    # train task (each draw's label a simulation); the test set's 4 + 4.
    samples = 4 * (200 + 100) + 2 * (4 + 4)
    assert (number(data[0]), number(data[1]), number(data[2])) == (400, samples, samples)
    # Stored first frames at the codec's planning ratio (the measured one is higher).
    assert float(data[3]) == pytest.approx(samples * 64 ** 2 / PLANNING_RATIO / 2 ** 20, abs=0.05)
    # RAND: at most 100 attempts per task; the ViT: the same plus a render per candidate.
    assert (number(evaluation[0]), number(evaluation[1])) == (2 * 100 * 2, 2 * 60)
    assert number(total[0]) == statuses + 400 + 400
    assert not (tmp_path / "home").exists() and not (tmp_path / "status").exists()


def test_cross_template_training_sees_every_training_template(pool, cache_dir):
    """phyre's cross-template dev split is 4 whole templates: training on
    train alone would see 16 of the 20; the runner trains on train + dev."""
    from lfid.experiment import TRAIN_SPLIT, spread_over_templates
    from lfid.tasks import get_fold, template_of

    fold = get_fold("ball_cross_template", 0)
    assert len({template_of(t) for t in fold.train}) == 16
    chosen = spread_over_templates(fold.split(TRAIN_SPLIT), SCALES["cpu"].train_tasks)
    assert len({template_of(t) for t in chosen}) == 20


def test_paper_scale_runs_ten_folds_unless_told():
    from lfid.experiment import folds_to_run

    exp1 = load_experiment("exp1")
    assert folds_to_run(exp1, SCALES["paper"]) == tuple(range(10))
    assert folds_to_run(exp1, SCALES["cpu"]) == exp1.folds == (0,)
    assert folds_to_run(exp1, SCALES["paper"], (3,)) == (3,)


def test_pretrained_and_compile_reach_every_cell(tmp_path):
    from lfid.experiment import train_config

    paper = SCALES["paper"]
    pretrained = {"vit": "/w/vit.pth", "timesformer": "/w/k600"}
    cells = {c.id: c for c in load_experiment("exp3").cells + load_experiment("exp1").cells}
    vit = train_config(paper, cells["vit"], tmp_path, tmp_path, None, pretrained, compile=True)
    assert vit.model_config["pretrained"] == "/w/vit.pth" and vit.compile
    gd = train_config(paper, cells["gd-nf4"], tmp_path, tmp_path, None, pretrained, compile=True)
    assert gd.model_config["pretrained"] == "/w/k600" and gd.micro_batch == 32
    serial = train_config(paper, cells["ad-serial"], tmp_path, tmp_path, tmp_path / "predrnn",
                          pretrained, compile=True)
    assert serial.model_config["classifier_pretrained"] == "/w/k600"
    assert serial.model_config["pretrained"] == str(tmp_path / "predrnn")
    assert vit.grad_clip is None  # the paper's recipe has no clipping
    # An AD cell with another classifier takes that family's weights, not TimeSformer's.
    video_ad = replace(cells["ad-parallel"], model_config={"classifier": "video-resnet"})
    other = train_config(paper, video_ad, tmp_path, tmp_path, None,
                         {**pretrained, "video-resnet": "/w/video.pth"})
    assert other.model_config["classifier_pretrained"] == "/w/video.pth"
    alone = train_config(paper, video_ad, tmp_path, tmp_path, None, pretrained)
    assert "classifier_pretrained" not in alone.model_config


def test_interrupted_training_resumes_in_the_rerun(tmp_path, pool, cache_dir, monkeypatch):
    """An experiment stopped in training (Ctrl-C saves a checkpoint) finishes
    on the next run from that checkpoint, keeping the cells already done."""
    import lfid.train as runner
    from lfid.train import train as real_train

    experiment = experiment_from_dict(
        {**TINY, "cells": [TINY["cells"][0], {**TINY["cells"][1], "heatmaps": False}]},
        "tiny.yaml")
    home, status = tmp_path / "home", tmp_path / "status"
    monkeypatch.setattr(runner, "train", lambda config, out, progress, log: real_train(
        config, out, progress=progress, stop_after_steps=2, log=log))
    with pytest.raises(KeyboardInterrupt):
        run_experiment(experiment, TINY_SCALE, home, cache_dir, pool,
                       ExperimentOptions(progress=False, status_root=status), log=lambda _: None)
    record = json.loads((experiment_folder(home, experiment, TINY_SCALE) / RECORD).read_text())
    assert [r["cell"] for r in record["records"]] == ["random"]
    monkeypatch.setattr(runner, "train", real_train)
    _, stages = run_experiment(experiment, TINY_SCALE, home, cache_dir, pool,
                               ExperimentOptions(progress=False, status_root=status),
                               log=lambda _: None)
    assert [s for s, _ in stages] == ["train", "evaluate"]
    run = next(r for r in json.loads((experiment_folder(home, experiment, TINY_SCALE) / RECORD)
                                     .read_text())["records"] if r["cell"] == "vit")["run"]
    metrics = [json.loads(line) for line in open(f"{run}/metrics.jsonl")]
    assert json.loads(open(f"{run}/summary.json").read())["steps"] == 4
    # Steps 1-2 before the stop, 3-4 after: the rerun ran only the remaining ones.
    assert [m["step"] for m in metrics if m["split"] == "train"] == [1, 2, 3, 4]


def _stored_record(tmp_path: Path, experiment_name: str,
                   eval_setup: str = "ball_within_template") -> Path:
    """A record.json as `lfid experiment` writes it, for two folds, with
    hand-picked values (no simulator, no store)."""
    from dataclasses import asdict

    experiment = load_experiment(experiment_name)
    records = []
    for fold, base in ((0, 20.0), (1, 30.0)):
        for index, cell in enumerate(experiment.cells):
            row = {"cell": cell.id, "label": cell.label, "eval_setup": eval_setup,
                   "fold": fold, "train_seconds": 10.0, "resolution": 64, "train_tasks": 250,
                   "test": {"bce": 0.5 + fold / 10, "dynamics": 0.01, "accuracy": 0.7}}
            if cell.evaluate:
                row["eval"] = {"auccess": base + index, "num_tasks": 50, "candidates": 1000,
                               "seconds": 5.0, "per_template": {"00000": base, "00001": index}}
            records.append(row)
    path = tmp_path / f"{experiment_name}-{eval_setup}" / RECORD
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"experiment": json.loads(json.dumps(asdict(experiment))),
                                "scale": asdict(SCALES["cpu"]), "records": records}))
    return path


def test_the_report_gives_each_rows_rank_size_beside_the_published_protocol(tmp_path):
    """PHYRE's DQN ranked 1,000 candidates on cross: a row ranked otherwise
    says so, and a published value of another protocol says so beside it."""
    both = []
    for cross_ranks in (1_000, 10_000):
        path = _stored_record(tmp_path / str(cross_ranks), "exp1", "ball_cross_template")
        data = json.loads(path.read_text())
        for row in data["records"]:
            if "eval" in row:
                row["eval"]["candidates"] = cross_ranks if row["cell"] == "dqn" else 10_000
        path.write_text(json.dumps(data))
        text = write_report([path], path.parent / "report.md").read_text()
        both.append(next(l for l in text.splitlines() if l.startswith("| DQN")))
    assert "(ranks 1,000) | 36.80 ± 9.70 (PHYRE paper) |" in both[0]
    assert "ranks" not in both[1].split("|")[2]
    assert ("36.80 ± 9.70 (PHYRE paper) (ranked 1,000 candidates; ours 10,000: not the same "
            "protocol)") in both[1]


def test_report_tables_from_stored_records_alone(tmp_path):
    paths = [_stored_record(tmp_path, name) for name in ("exp1", "exp2", "exp3", "exp4")]
    report = write_report(paths, tmp_path / "out" / "report.md")
    text = report.read_text()
    for title in ("Exp. 1", "Exp. 2", "Exp. 3", "Exp. 4"):
        assert f"## {title}" in text
    # exp1: random is cell 0, the ViT cell 1: folds give 20, 30 and 21, 31.
    # RAND's source is not stored here: its value says so, and the sources
    # section names where a reader finds each value.
    assert "| random | 25.00 ± 7.07 (2 of 10 folds) | 13.70 ± 0.50 (PHYRE paper, unverified) |" \
        in text
    sources = text[text.index("## Sources of the published values"):]
    assert "- RAND, PHYRE paper: Bakhtin et al." in sources and "arXiv:1908.05656" in sources
    assert "stands unverified" in sources.split("\n- ")[1]
    assert "- ViT, paper Tables 1, 4: On the Learning Mechanisms" in sources
    assert "unverified" not in next(l for l in sources.splitlines() if l.startswith("- ViT"))
    assert "| ViT (LfI) | 26.00 ± 7.07 (2 of 10 folds) | 84.16 ± 0.30 (paper Tables 1, 4) |" in text
    # A published row's headline is the paper's printed number, other sources labelled.
    assert ("| RPIN (LfD (object, AD)) | – | 85.49 (paper Tables 1, 4); RPIN model zoo, "
            "unverified: 85.20 ± 0.70 (folds 0-9) |") in text
    # exp2's 4- and 8-frame cells run 3 seeds each (cells 3-5 and 6-8): 23-25 and
    # 33-35, 26-28 and 36-38 over the folds, one row each.
    assert "| TimeSformer, 4 simulator frames | 29.00 ± 5.55 (3 seeds, 2 of 10 folds) |" in text
    assert ("| TimeSformer, 8 simulator frames | 32.00 ± 5.55 (3 seeds, 2 of 10 folds) | 96.64 ("
            "paper text" in text)
    # A seeded cell stopped part-way says how many of its seeds ran, and
    # gives one seed's value without a spread.
    exp2 = json.loads(paths[1].read_text())
    for row in exp2["records"]:
        if row["cell"] in ("gd-nf8-s1", "gd-nf8-s2"):
            del row["eval"]
    paths[1].write_text(json.dumps(exp2))
    partial = write_report([paths[1]], tmp_path / "partial" / "report.md").read_text()
    assert "| TimeSformer, 8 simulator frames | 31.00 ± 7.07 (1 of 3 seeds, 2 of 10 folds) |" \
        in partial
    next(r for r in exp2["records"] if r["cell"] == "gd-nf8" and r["fold"] == 1).pop("eval")
    paths[1].write_text(json.dumps(exp2))
    one = write_report([paths[1]], tmp_path / "one" / "report.md").read_text()
    assert "| TimeSformer, 8 simulator frames | 26.00 (1 of 3 seeds, 1 of 10 folds) |" in one
    assert (tmp_path / "out" / "exp2-frames.png").stat().st_size > 0
    # exp3's Table 3: the serial row's BCE over the two folds is 0.55 ± 0.0707.
    assert ("| PredRNN + TimeSformer, serial | within | 0.5500 ± 0.0707 (2 of 10 folds) | 0.1285 | "
            "0.0100 ± 0.0000 (2 of 10 folds) | 0.0003 |") in text
    assert "| PredRNN-v2 alone (serial, part 1) | no classifier | – |" in text
    assert "| 00000 | 25.0 | 25.0 |" in text  # per-template, mean over folds
    assert "preset `cpu`, cpu models, 64 px, 250 train tasks, 50 test tasks x 1000 candidates, folds 0, 1 (2 of 10)" in text
    assert "RAND is PHYRE's RandomAgent" in text
    # The RAND note's figures are PHYRE-B's: a two-ball record goes without them.
    two_balls = write_report([_stored_record(tmp_path, "exp1", "two_balls_within_template")],
                             tmp_path / "out2b" / "report.md").read_text()
    assert "| random | 25.00 ± 7.07 (2 of 10 folds) | – |" in two_balls
    assert "RandomAgent" not in two_balls


def _results_with(tmp_path: Path, name: str, solved: int, tasks: int = 50) -> str:
    """An evaluation folder whose results.json has ``solved`` of ``tasks``
    test tasks solved at the first attempt (a credit of 100 each); the
    scorer is PHYRE's RAND (no seed) for ``name`` random, else the run ``name``."""
    folder = tmp_path / "eval" / name
    folder.mkdir(parents=True)
    per_task = {f"{i:05d}:000": {"attempts": 1 if i < solved else 100, "solved": i < solved}
                for i in range(tasks)}
    scorer = {"name": "random"} if name == "random" else {"name": f"model:{name}", "run": name}
    (folder / "results.json").write_text(json.dumps(
        {"eval_setup": "ball_within_template", "fold": 0, "split": "test", "scorer": scorer,
         "tasks": per_task}))
    return str(folder)


def _record_of_random_and_three_vit_seeds(tmp_path: Path) -> tuple:
    """(path, data): exp1's record cut to random (5 of 50 tasks solved at
    once) and the ViT on 3 seeds (30, 29, 31 of 50), each with its results.json."""
    path = _stored_record(tmp_path, "exp1")
    data = json.loads(path.read_text())
    # Of exp1's cells, random and the ViT (the DQN's evaluations are not made here).
    data["experiment"]["cells"] = data["experiment"]["cells"][:2]
    data["records"] = [r for r in data["records"] if r["fold"] == 0
                       and r["cell"] in ("random", "vit")]
    # random: 5 of 50 tasks solved at once; ViT: 30 of 50, on 3 seeds of 29-31.
    ids = [c["id"] for c in data["experiment"]["cells"]]
    assert ids[:2] == ["random", "vit"]
    data["experiment"]["cells"] += [{**data["experiment"]["cells"][1], "id": f"vit-s{s}",
                                     "group": "vit"} for s in (1, 2)]
    vit = next(r for r in data["records"] if r["cell"] == "vit")
    data["records"] += [{**vit, "cell": f"vit-s{s}", "eval": dict(vit["eval"])} for s in (1, 2)]
    for row in data["records"]:
        solved = {"random": 5, "vit": 30, "vit-s1": 29, "vit-s2": 31}[row["cell"]]
        row["eval"]["folder"] = _results_with(tmp_path, row["cell"], solved)
    path.write_text(json.dumps(data))
    return path, data


def test_the_ordering_line_gives_each_neighbouring_pair_its_interval(tmp_path):
    from lfid.report.experiments import ExperimentRecord, ordering_lines

    path, data = _record_of_random_and_three_vit_seeds(tmp_path)
    lines = ordering_lines(ExperimentRecord(path))
    assert lines[0] == ("- within (1 fold; ± is the std over seeds of the fold mean): ViT (LfI) "
                        "60.00 ± 2.00 (3 seeds) > random 10.00 (1 seed)")
    assert lines[1].startswith("  - ViT (LfI) above random by 50.00 [")
    assert "(50 tasks, 1 fold, 3 vs 1 seeds; 95 % over new seeds and new tasks" in lines[1]
    # `lfid compare` reads a record's cell (every seed) as a side.
    from lfid.statistics import load_side

    vit = load_side("ViT", [f"{path}:vit"])
    assert (vit.seeds, vit.auccess()) == (3, 60.0)
    with pytest.raises(LfidError, match="no evaluated cell 'rpin'"):
        load_side("RPIN", [f"{path}:rpin"])
    # Two cells one task apart are within the noise of 50 tasks.
    for row in data["records"]:
        if row["cell"] == "random":
            row["eval"]["folder"] = _results_with(tmp_path / "close", "random", 29)
    path.write_text(json.dumps(data))
    lines = ordering_lines(ExperimentRecord(path))
    assert lines[1].startswith("  - ViT (LfI) and random are not distinguishable at this size: "
                               "difference 2.00 [")
    # A record whose evaluations are gone has no ordering to give.
    for row in data["records"]:
        row["eval"]["folder"] = str(tmp_path / "gone")
    path.write_text(json.dumps(data))
    assert ordering_lines(ExperimentRecord(path)) == []


def test_an_archived_record_keeps_its_intervals_once_the_store_is_gone(tmp_path, capsys):
    from lfid.report.experiments import ExperimentRecord, ordering_lines
    from lfid.statistics import load_side

    path, data = _record_of_random_and_three_vit_seeds(tmp_path / "home")
    for cell in ("vit", "vit-s1"):  # every run's map is <run>/heatmaps.png
        heatmap = tmp_path / "home" / "runs" / cell / "heatmaps.png"
        heatmap.parent.mkdir(parents=True)
        heatmap.write_bytes(f"the map of {cell}".encode())
        next(r for r in data["records"] if r["cell"] == cell)["heatmaps"] = str(heatmap)
    path.write_text(json.dumps(data))
    live = ordering_lines(ExperimentRecord(path))
    assert lfid.cli.main(["archive", str(path), str(tmp_path / "kept")]) == 0
    shutil.rmtree(tmp_path / "home")  # the store, the live record and its heat map are gone
    kept = tmp_path / "kept" / "record.json"
    stored = json.loads(kept.read_text())
    assert {r["eval"]["folder"].split("/")[0] for r in stored["records"]} == {"evaluations"}
    assert ordering_lines(ExperimentRecord(kept)) == live  # the same intervals, from the archive
    assert load_side("ViT", [f"{kept}:vit"]).auccess() == 60.0
    # The archive's folder names its record wherever a record is read.
    folder = tmp_path / "kept"
    assert ordering_lines(ExperimentRecord(folder)) == live
    assert load_side("ViT", [f"{folder}:vit"]).auccess() == 60.0
    for cell in ("vit", "vit-s1"):
        kept_map = next(r for r in stored["records"] if r["cell"] == cell)["heatmaps"]
        assert (tmp_path / "kept" / kept_map).read_bytes() == f"the map of {cell}".encode()
    report = write_report([kept], tmp_path / "report" / "report.md")
    assert (report.parent / "exp1-vit-within0-heatmaps.png").read_bytes() == b"the map of vit"
    # The archive is read from wherever it is moved.
    shutil.move(tmp_path / "kept", tmp_path / "moved")
    assert ordering_lines(ExperimentRecord(tmp_path / "moved" / "record.json")) == live
    # An archive can be archived again (its paths are relative); one whose
    # evaluations are gone cannot.
    assert lfid.cli.main(["archive", str(tmp_path / "moved"), str(tmp_path / "x")]) == 0
    assert ordering_lines(ExperimentRecord(tmp_path / "x" / "record.json")) == live
    shutil.rmtree(tmp_path / "moved" / "evaluations")
    capsys.readouterr()
    assert lfid.cli.main(["archive", str(tmp_path / "moved" / "record.json"), str(tmp_path / "y")]) == 2
    assert "is missing, so cell 'random' cannot be archived" in capsys.readouterr().err


def test_report_refuses_a_file_that_is_not_a_record(tmp_path):
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"auccess": 1.0}))
    with pytest.raises(LfidError, match="not an experiment record"):
        write_report([path], tmp_path / "report.md")


def test_the_report_says_in_one_line_which_families_replaced_the_models(tmp_path):
    from lfid.report.experiments import write_report

    def report(name, families):
        path = _stored_record(tmp_path / f"{name}-{families}", name)
        data = json.loads(path.read_text())
        data["scale"]["families"] = families
        path.write_text(json.dumps(data))
        return write_report([path], path.parent / "report.md").read_text()

    line = ("Model families: the `cnn` set (vit -> pixel-resnet, timesformer -> video-resnet, "
            "AD's classifier too); `--families transformers` trains the models as named.")
    assert report("exp1", "cnn").count(line) == 1
    assert "Model families" not in report("exp1", "transformers")
    assert "Model families" not in report("exp4", "cnn")  # it keeps its models by name
    # The demo's cells give the CNNs their deep stem, which a ViT or TimeSformer refuses.
    demo = report("demo", "cnn")
    assert "`--families transformers`" not in demo
    assert demo.count("its cells set options of those models alone (the demo's deep stem), "
                      "so they do not run as named.") == 1


def test_a_record_drops_the_rows_of_cells_its_edited_file_no_longer_has(tmp_path):
    from lfid.experiment.records import CellRecord, stored_rows, write_record

    both = experiment_from_dict(TINY, "tiny.yaml")
    rows = {(c.id, "ball_within_template", 0): CellRecord(c.id, c.label, "ball_within_template", 0)
            for c in both.cells}
    path, log = tmp_path / RECORD, []
    write_record(path, both, TINY_SCALE, dict(rows), "test", log.append)
    assert {key[0] for key in stored_rows(path)} == {"random", "vit"}
    edited = experiment_from_dict({**TINY, "cells": TINY["cells"][:1]}, "tiny.yaml")
    write_record(path, edited, TINY_SCALE, {}, "test", log.append)
    assert {key[0] for key in stored_rows(path)} == {"random"}
    assert any("no longer has: vit" in line for line in log)
