"""The demo's configuration (its full run takes minutes: `make demo`)."""

from __future__ import annotations

import pytest

from lfid.demo import DEMO_EXPERIMENT, DEMO_SCALE, demo_options, run_demo
from lfid.experiment import SCALES, load_experiment, spread_over_templates
from lfid.tasks import template_of


def test_demo_subset_covers_all_25_templates(fold0):
    scale = SCALES[DEMO_SCALE]
    train = spread_over_templates(fold0.train_and_dev, scale.train_tasks, scale.templates)
    test = spread_over_templates(fold0.test, scale.test_tasks, scale.templates)
    assert len({template_of(t) for t in train}) == 25 == len({template_of(t) for t in test})
    assert (len(train), len(test)) == (250, 50)  # 10 and 2 of each template
    assert not set(train) & set(test)


def test_cpu_scale_spreads_cross_template_tasks_over_the_split_templates(pool, cache_dir):
    from lfid.tasks import get_fold

    fold = get_fold("ball_cross_template", 0)
    test = spread_over_templates(fold.test, SCALES["cpu"].test_tasks)
    counts = {t: sum(template_of(x) == t for x in test) for t in {template_of(x) for x in test}}
    assert len(counts) == len({template_of(x) for x in fold.test}) == 5
    assert set(counts.values()) == {10} and len(test) == 50


def test_demo_dry_run_plans_lfi_gd_and_random_and_writes_nothing(tmp_path, cache_dir):
    lines = []
    assert run_demo(tmp_path, cache_dir, num_workers=1, dry_run=True, log=lines.append) is None
    text = "\n".join(lines)
    cells = {c.id: c for c in load_experiment(DEMO_EXPERIMENT).cells}
    assert cells["vit"].model == "vit" and cells["vit"].input == "image"
    assert cells["gd-nf8"].model == "timesformer" and cells["gd-nf8"].num_frames == 8
    assert cells["random"].scorer == "random"
    # 3 seeds of each learned cell, at the 32 px, stem and steps it was sized at on dev
    # (tune-demo.yaml's pass 4).
    tuned = {c.id: c for c in load_experiment("tune-demo").cells}
    for cell, sized in (("vit", "lfi-deep"), ("gd-nf8", "gd8-deep")):
        assert [c.seed for c in cells.values() if c.group == cell] == [0, 1, 2]
        assert cells[cell].model_config == tuned[sized].model_config == {"image_size": 32,
                                                                         "stem": "deep"}
        assert cells[cell].data == tuned[sized].data
        assert cells[cell].train["cpu"]["max_steps"] == tuned[sized].train["cpu"]["max_steps"]
    # The cpu scale trains its CNN set for them (SCALES["cpu"].families).
    for stage in ("would evaluate: random-within0-", "would train: pixel-resnet-within0-",
                  "would train: video-resnet-nf8-within0-", "would build data: within0-traindev-"):
        assert stage in text
    assert text.count("would train:") == 6
    assert not any(tmp_path.iterdir())  # a dry run writes nothing


@pytest.mark.parametrize("cores, processes", [(1, 1), (2, 2), (16, 2)])
def test_the_demo_trains_two_at_a_time_where_there_are_two_cores(monkeypatch, cores, processes):
    import lfid.demo

    monkeypatch.setattr(lfid.demo, "usable_cores", lambda: cores)
    assert demo_options().train_processes == processes
    assert demo_options(train_processes=1).train_processes == 1  # the flag decides
