"""The plan: a pure function from (experiment, scale, setups, folds) to a
graph of hash-named stages, made without a simulator or a store."""

from __future__ import annotations

from dataclasses import replace

import pytest

from lfid.errors import LfidError

from lfid.experiment import SCALES, experiments_folder, load_experiment, plan_experiment
from lfid.experiment.plan import DATA, EVALUATE, STATUS_CACHE, TRAIN


def _plan(name, tmp_path, **kwargs):
    return plan_experiment(load_experiment(name), SCALES["cpu"], tmp_path / "home",
                           tmp_path / "status", **kwargs)


def test_experiment_names_resolve_to_one_file_or_fail_with_one_sentence():
    """A file's full stem wins over a longer file it begins (tune-video, not
    tune-video-levers); a prefix of one stem names that file; a prefix of
    several, or of none, is refused with one sentence."""
    from lfid.errors import LfidError
    from lfid.experiment.spec import experiment_file

    assert experiment_file("tune-video").name == "tune-video.yaml"
    assert experiment_file("tune-video-lev").name == "tune-video-levers.yaml"
    assert load_experiment("exp2").name == "exp2"
    with pytest.raises(LfidError, match=r"begins \d+ files \(tune-cpu, tune-demo, tune-resnets, "
                                        r"tune-video, tune-video-levers\); pass one"):
        experiment_file("tune")
    with pytest.raises(LfidError, match="No experiment file 'exp9'"):
        load_experiment("exp9")


def test_serial_ad_trains_after_its_predictor(tmp_path):
    plan = _plan("exp3", tmp_path)
    cells = {c.cell.id: c for c in plan.cells}
    serial = plan.stages[cells["ad-serial"].train]
    predictor = cells["predrnn"].train
    assert predictor in serial.needs
    assert serial.config.model_config["pretrained"] == str(plan.stages[predictor].output)
    order = [s.name for s in plan.of_cell(cells["ad-serial"])]
    assert order.index(predictor) < order.index(serial.name)
    assert cells["predrnn"].evaluate is None  # PredRNN alone ranks nothing


def test_shared_stages_are_one_stage_and_a_fold_is_read_once(tmp_path):
    plan = _plan("exp5", tmp_path)
    base = next(c for c in plan.cells if c.cell.id == "gd-nf4")
    rungs = [c for c in plan.cells if c.cell.degrade and c.cell.degrade["regime"] == "test"
             and c.cell.seed == base.cell.seed]
    assert rungs and all(r.train == base.train for r in rungs), "a test-regime rung is scored, " \
        "not trained: it uses its base cell's run"
    trained = [c for c in plan.cells if c.cell.degrade and c.cell.degrade["regime"] == "train"]
    assert all(c.train != base.train for c in trained)
    assert all(plan.stages[c.dynamics_error].needs for c in rungs + trained)
    kinds = [s.kind for s in plan.stages.values()]
    assert kinds.count(TRAIN) == len({c.train for c in plan.cells if c.train})
    # Every stage's inputs come before it.
    seen = set()
    for cell in plan.cells:
        for stage in plan.of_cell(cell):
            assert set(stage.needs) <= seen | set(), (stage.name, stage.needs)
            seen.add(stage.name)


def test_a_plan_names_its_folders_by_config_and_touches_nothing(tmp_path):
    first = _plan("exp1", tmp_path, setups=("within", "cross"), folds=(0, 1))
    again = _plan("exp1", tmp_path, setups=("within", "cross"), folds=(0, 1))
    assert first.stages.keys() == again.stages.keys()
    assert [s.output for s in first.stages.values()] == [s.output for s in again.stages.values()]
    cells = load_experiment("exp1").cells
    online = [c for c in cells if c.online]  # DQN-O and MEM-O: on cross alone
    assert len(first.cells) == 2 * 2 * (len(cells) - len(online)) + 2 * len(online)
    data = [s for s in first.stages.values() if s.kind == DATA]
    # train and test, 4 folds, first frames (ViT) and scenes (DQN)
    assert len({s.output for s in data}) == len(data) == 2 * 2 * 2 * 2
    assert {s.kind for s in first.stages.values()} >= {STATUS_CACHE, DATA, TRAIN, EVALUATE}
    assert not (tmp_path / "home").exists() and not (tmp_path / "status").exists()


def test_the_paper_scale_plans_ten_folds_of_whole_splits(tmp_path):
    plan = plan_experiment(load_experiment("exp1"), SCALES["paper"], tmp_path, tmp_path)
    folds = {c.fold for c in plan.cells}
    assert folds == set(range(10))
    evaluation = next(s for s in plan.stages.values() if s.kind == EVALUATE)
    assert len(evaluation.tasks) == 500 and evaluation.config.candidates == 10_000


def test_phyres_agents_rank_phyres_candidates_at_the_paper_scale(tmp_path):
    """PHYRE's DQN ranks 10,000 candidates on ball within, 1,000 on ball cross
    and 100,000 on both two-ball setups; its MEM re-ranks 1,000, 100,000 on
    two-ball within (dqn_ranks, mem_ranks); every other cell the scale's
    10,000, and the cpu scale ranks 1,000 for every cell."""
    def ranked(name, scale, setups=None):
        plan = plan_experiment(load_experiment(name), SCALES[scale], tmp_path, tmp_path,
                               setups=setups, folds=(0,))
        return {(c.cell.group or c.cell.id, c.eval_setup): plan.stages[c.evaluate].config.candidates
                for c in plan.cells if c.evaluate}

    exp1 = ranked("exp1", "paper")
    assert exp1[("dqn", "ball_within_template")] == 10_000
    assert exp1[("dqn", "ball_cross_template")] == 1_000
    assert exp1[("vit", "ball_cross_template")] == exp1[("random", "ball_cross_template")] == 10_000
    tiers = ranked("tiers", "paper", ("within", "2b-within"))
    assert tiers[("dqn", "two_balls_within_template")] == 100_000
    assert tiers[("mem", "two_balls_within_template")] == 100_000
    assert tiers[("mem", "ball_within_template")] == 1_000
    assert tiers[("gd-nf4", "two_balls_within_template")] == 10_000
    assert set(ranked("tiers", "cpu").values()) == {1_000}
    from lfid.errors import LfidError
    from lfid.experiment import experiment_from_dict

    with pytest.raises(LfidError, match="ranks maps a scale"):
        experiment_from_dict({"name": "x", "title": "x", "cells": [
            {"id": "dqn", "label": "DQN", "model": "dqn", "input": "scene",
             "ranks": {"paper": {"within": 0}}}]}, "x.yaml")


def test_heat_maps_are_planned_only_for_scorers_of_first_frames(tmp_path):
    from lfid.experiment import experiment_from_dict
    from lfid.experiment.plan import HEATMAPS

    cells = [{"id": "vit", "label": "ViT", "published": "ViT", "model": "vit", "heatmaps": True},
             {"id": "gd", "label": "GD", "published": "TimeSformer, 4 simulator frames",
              "model": "timesformer", "input": "clip", "num_frames": 4, "heatmaps": True}]
    plan = plan_experiment(experiment_from_dict({"name": "maps", "title": "Maps", "cells": cells},
                                                "maps.yaml"),
                           replace(SCALES["cpu"], heatmap_actions=123), tmp_path, tmp_path)
    maps = {c.cell.id: c.heatmaps for c in plan.cells}
    assert maps["vit"] is not None and plan.stages[maps["vit"]].kind == HEATMAPS
    assert plan.stages[maps["vit"]].options["num_actions"] == 123, "the scale sets the map's size"
    assert maps["gd"] is None, "a GD model scores rollouts: it has no map of first frames"


def test_exp4_trains_the_vit_on_both_readings_of_the_paper_lfi_data(tmp_path):
    """The paper's text (RPIN's 100 solved + 400 unsolved per task) and the
    authors' code (up to 1,000 + 1,000): two ViT cells, two training sets at
    the scale's resolution (docs/paper-scale.md)."""
    for scale, resolution in (("paper", 224), ("cpu", 64)):
        plan = plan_experiment(load_experiment("exp4"), SCALES[scale], tmp_path, tmp_path,
                               setups=("within",), folds=(0,))
        cells = {c.cell.id: c for c in plan.cells}
        code, text = (plan.stages[cells[i].train_data].config for i in ("vit", "vit-rpin"))
        assert (code.positives, code.negatives) == (1000, 1000)
        assert (text.positives, text.negatives, text.near_solved) == (100, 400, 0)
        assert code.resolution == text.resolution == resolution
        assert cells["vit"].train != cells["vit-rpin"].train


def test_exp4_gives_the_action_as_pixels_and_as_film_on_the_same_cpu_data(tmp_path):
    """The pixel-resnet and DQN cells train on the same actions of the same
    tasks at the cpu scale: every valid one of the cache, no near-solved draws."""
    plan = plan_experiment(load_experiment("exp4"), SCALES["cpu"], tmp_path, tmp_path,
                           setups=("within",), folds=(0,))
    cells = {c.cell.id: c for c in plan.cells}
    pixels, film = (plan.stages[cells[i].train_data].config for i in ("pixel-resnet", "film-resnet"))
    assert (pixels.frames, film.frames) == (1, 0)
    for field in ("num_actions", "positives", "negatives", "near_solved", "resolution", "tasks"):
        assert getattr(pixels, field) == getattr(film, field), field
    assert pixels.positives >= pixels.num_actions and pixels.near_solved == 0
    assert {c.cell.id for c in plan.cells} >= {"pixel-resnet-s1", "film-resnet-s2"}


def test_the_action_input_file_reruns_exp4s_pair_as_the_same_runs(tmp_path):
    """action-input.yaml is exp4's pixel / FiLM pair alone: the same training
    and evaluation stages, so either file finds the other's runs."""
    def pair(name):
        plan = plan_experiment(load_experiment(name), SCALES["cpu"], tmp_path, tmp_path,
                               setups=("within",), folds=(0,))
        return {c.cell.id: (c.train, c.evaluate) for c in plan.cells
                if c.cell.group in ("pixel-resnet", "film-resnet")}

    ours = pair("action-input")
    assert len(ours) == 6 and ours == pair("exp4")


def test_phyres_online_agents_run_on_the_cross_setups_alone_from_the_offline_runs(tmp_path):
    """DQN-O fine-tunes 5 iterations a task and MEM-O weighs the test
    simulations 10 (ball cross) or 1 (two-ball cross), as PHYRE's dqn_onlines
    and mem_onlines; within they are the offline agents, so not planned."""
    from lfid.errors import LfidError
    from lfid.experiment import experiment_from_dict

    for name, setups in (("exp1", ("ball_within_template", "ball_cross_template")),
                         ("tiers", None)):
        plan = plan_experiment(load_experiment(name), SCALES["paper"], tmp_path, tmp_path,
                               folds=(0,))
        online = {(c.cell.id, c.eval_setup): c for c in plan.cells  # seed 0's
                  if c.cell.id in ("dqn-o", "mem-o")}
        expected = {("dqn-o", "ball_cross_template"): 5, ("mem-o", "ball_cross_template"): 10}
        if name == "tiers":
            expected.update({("dqn-o", "two_balls_cross_template"): 5,
                             ("mem-o", "two_balls_cross_template"): 1})
        assert {k: plan.stages[c.evaluate].options["online"] for k, c in online.items()} == expected
        offline = {(c.cell.id, c.eval_setup): c for c in plan.cells if c.cell.id == "dqn"}
        tuned = online[("dqn-o", "ball_cross_template")]
        assert tuned.train == offline[("dqn", "ball_cross_template")].train   # the same run
        assert tuned.evaluate != offline[("dqn", "ball_cross_template")].evaluate
        assert plan.stages[tuned.evaluate].config.candidates == 1_000         # dqn_ranks
    with pytest.raises(LfidError, match="only online scorers .* and dqn cells .* learn online"):
        experiment_from_dict({"name": "x", "title": "x", "cells": [
            {"id": "vit", "label": "ViT", "model": "vit", "online": {"cross": 5}}]}, "test")
    with pytest.raises(LfidError, match="fine-tune iterations"):
        experiment_from_dict({"name": "x", "title": "x", "cells": [
            {"id": "d", "label": "D", "model": "dqn", "input": "scene", "online": {"cross": 0.5}}]}, "test")


def test_two_ball_setups_plan_their_tiers_caches_and_no_heat_maps(tmp_path):
    from lfid.experiment.plan import HEATMAPS

    plan = plan_experiment(load_experiment("exp1"), SCALES["cpu"], tmp_path / "home",
                           tmp_path / "status", setups=("2b-within", "2b-cross"), folds=(0,))
    caches = [s for s in plan.stages.values() if s.kind == STATUS_CACHE]
    assert caches and all(s.output.parent == tmp_path / "status" / "two_balls" for s in caches)
    assert {s.config.eval_setup for s in plan.stages.values() if s.kind == DATA} == {
        "two_balls_within_template", "two_balls_cross_template"}
    assert not [s for s in plan.stages.values() if s.kind == HEATMAPS], "PHYRE-2B has no heat map"
    assert {c.cell.id for c in plan.cells} >= {"random", "dqn"}


@pytest.mark.parametrize("scale", ["cpu", "paper"])
@pytest.mark.parametrize("name", sorted(p.stem for p in experiments_folder().glob("*.yaml")))
def test_every_experiment_file_plans_on_both_two_ball_setups(name, scale, tmp_path):
    """`lfid experiment NAME --setups 2b-within,2b-cross` for every file: each
    cell is planned on both setups (an online agent on 2b-cross alone), every
    dataset and status cache is of the two-ball tier, and no heat map is drawn
    (PHYRE-2B has none)."""
    from lfid.experiment.plan import HEATMAPS

    experiment = load_experiment(name)
    if experiment.scales and scale not in experiment.scales:  # the demo's files: cpu alone
        with pytest.raises(LfidError, match=f"^{name} is written for the cpu scale"):
            plan_experiment(experiment, SCALES[scale], tmp_path / "home", tmp_path / "status")
        return
    plan = plan_experiment(experiment, SCALES[scale], tmp_path / "home", tmp_path / "status",
                           setups=("2b-within", "2b-cross"), folds=(0,))
    online = sum(1 for c in experiment.cells if c.online)
    assert len(plan.cells) == 2 * len(experiment.cells) - online
    stages = plan.stages.values()
    assert {s.config.eval_setup for s in stages if s.kind == DATA} == {
        "two_balls_within_template", "two_balls_cross_template"}
    assert all(s.output.parent == tmp_path / "status" / "two_balls"
               for s in stages if s.kind == STATUS_CACHE)
    assert not [s for s in stages if s.kind == HEATMAPS]


def test_a_family_set_replaces_the_files_models_and_its_record_is_its_own(tmp_path):
    from lfid.experiment.records import experiment_folder

    cnn, named = (replace(SCALES["cpu"], families=f) for f in ("cnn", "transformers"))

    def trained(name, scale):
        plan = plan_experiment(load_experiment(name), scale, tmp_path / "home",
                               tmp_path / "status")
        return {c.cell.id: (plan.stages[c.train].config, c.cell.label) for c in plan.cells
                if c.train}, plan

    runs, plan = trained("exp3", cnn)
    assert runs["gd-nf4"][0].model == "video-resnet"
    assert runs["gd-nf4"][1] == "video CNN, 4 simulator frames"
    for ad in ("ad-serial", "ad-parallel"):  # AD's classifier is the video CNN too
        assert runs[ad][0].model == "ad"
        assert runs[ad][0].model_config["classifier"] == "video-resnet", ad
    assert runs["predrnn"][0].model == "predrnn"
    demo, _ = trained("demo", cnn)
    assert demo["vit"][0].model == "pixel-resnet" and demo["vit"][1] == "pixel ResNet (LfI)"
    as_named, _ = trained("check-fold1", named)
    assert as_named["vit"][0].model == "vit" and as_named["gd-nf8"][0].model == "timesformer"
    # The demo's cells set a CNN option (the deep stem): the models as named are refused
    # before anything runs, not in a training job.
    with pytest.raises(LfidError, match="^cell vit's model config: 'stem' is not an option of vit"):
        trained("demo", named)
    # A file that compares families by name keeps them under any set.
    kept, kept_plan = trained("exp4", cnn)
    assert {c.model for c, _ in kept.values()} >= {"vit", "swin", "beit"}
    home = tmp_path / "home"
    assert experiment_folder(home, plan.experiment, cnn).name == "exp3-cpu-cnn"
    assert experiment_folder(home, plan.experiment, named).name == "exp3-cpu"
    assert experiment_folder(home, kept_plan.experiment, cnn).name == "exp4-cpu"
    with pytest.raises(Exception, match="families must be one of"):
        replace(SCALES["cpu"], families="lstm")


def test_without_test_losses_no_test_samples_nor_their_status_cache_are_planned(tmp_path):
    """The demo shows no Table 3: none of its cells builds test samples,
    so the test tasks' statuses are not cached; with test_losses (every
    other file) each trained cell measures its losses on them."""
    demo, exp2 = _plan("demo", tmp_path), _plan("exp2", tmp_path)
    for plan, tested in ((demo, False), (exp2, True)):
        trained = [c for c in plan.cells if c.train]
        assert trained and all((c.test_data is not None) is tested for c in trained)
        assert all((plan.stages[c.train].config.test_data is not None) is tested
                   for c in trained)
        caches = [s.name for s in plan.stages.values() if s.kind == STATUS_CACHE]
        assert any(" test tasks" in name for name in caches) is tested, caches
    with pytest.raises(LfidError, match="the figure losses shows the test losses"):
        replace(load_experiment("exp3"), test_losses=False)  # exp3 draws Table 3


def test_cells_named_run_with_their_predictors_and_the_record_keeps_the_file(tmp_path):
    """--cells ad-serial runs its three seeds and the PredRNN seeds they
    train from, nothing else; the plan's experiment (what the record is
    written against) keeps every cell, so the others' rows stay."""
    plan = _plan("mini32", tmp_path, setups=("cross",), cells=("ad-serial",))
    assert sorted(c.cell.id for c in plan.cells) == [
        "ad-serial", "ad-serial-s1", "ad-serial-s2", "predrnn", "predrnn-s1", "predrnn-s2"]
    serial = next(c for c in plan.cells if c.cell.id == "ad-serial-s1")
    assert plan.stages[next(c for c in plan.cells if c.cell.id == "predrnn-s1").train].name \
        in plan.stages[serial.train].needs
    assert len(plan.experiment.cells) == len(load_experiment("mini32").cells)
    one = _plan("mini32", tmp_path, setups=("within",), cells=("vit-s1", "random"))
    assert sorted(c.cell.id for c in one.cells) == ["random", "vit-s1"]
    with pytest.raises(LfidError, match="mini32 has no cell 'gd-nf16'; its cells are ad-parallel, "
                                        "ad-serial, dqn, gd-nf1, gd-nf2, gd-nf4, gd-nf8, predrnn, "
                                        "random, vit"):
        _plan("mini32", tmp_path, cells=("gd-nf16",))


@pytest.mark.parametrize("cells", [[], "vit", [3], [""]])
def test_bad_cell_lists_are_refused_in_one_sentence(cells):
    from lfid.experiment.options import ExperimentOptions

    with pytest.raises(LfidError, match="cells is a list of cell ids"):
        ExperimentOptions(cells=cells)
