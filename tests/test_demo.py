"""The demo's fixed subset (its full run takes minutes: `make demo`)."""

from __future__ import annotations

from lfid.demo import DemoConfig, _first_of_each_template
from lfid.tasks import template_of


def test_demo_subset_covers_all_25_templates(fold0):
    config = DemoConfig()
    train = _first_of_each_template(fold0.train, config.train_per_template)
    test = _first_of_each_template(fold0.test, config.test_per_template)
    assert len({template_of(t) for t in train}) == 25 == len({template_of(t) for t in test})
    assert len(train) == 25 * config.train_per_template and len(test) == 25 * config.test_per_template
    assert not set(train) & set(test)
    assert all(any(t.startswith(p) for t in test) for p in config.heatmap_tasks)
