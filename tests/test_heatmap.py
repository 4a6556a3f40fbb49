"""Heat maps: positions in scene pixels, origin bottom left, as PHYRE draws the ball."""

from __future__ import annotations

import numpy as np

from lfid.report.heatmap import ball_positions, task_map, write_heatmaps
from lfid.tasks import standard_actions


def test_positions_are_where_phyre_draws_the_ball(pool, fold0):
    task = fold0.test[0]
    actions = standard_actions(40)
    first = pool.first_frames([task] * len(actions), actions)
    positions = ball_positions(actions)
    checked = 0
    for frame, valid, (x, y) in zip(first.frames, first.valid, positions):
        if not valid:
            continue
        rows, cols = np.nonzero(frame == 1)  # the red ball; row 0 is the bottom of the scene
        assert abs(cols.mean() - x) < 1.5 and abs(rows.mean() - y) < 1.5
        checked += 1
    assert checked >= 20


def test_heatmap_png_with_and_without_a_model(pool, fold0, tmp_path):
    item = task_map(fold0.test[0], pool, num_actions=300)
    assert item.positions.shape == (300, 2) and item.likelihood is None
    assert set(np.unique(item.statuses)) <= {-1, 0, 1}
    path = write_heatmaps([item, item], tmp_path / "maps.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_predicted_map_from_a_run(pool, fold0, tiny_data, tmp_path):
    from lfid.scoring import ModelScorer
    from lfid.train import TrainConfig, train

    train(TrainConfig(train_data=str(tiny_data["train"]), max_steps=2, batch_size=8),
          tmp_path / "run", progress=False)
    item = task_map(fold0.test[0], pool, ModelScorer(tmp_path / "run"), num_actions=200)
    invalid = item.statuses == 0
    assert np.isnan(item.likelihood[invalid]).all()
    assert ((item.likelihood[~invalid] > 0) & (item.likelihood[~invalid] < 1)).all()
    assert write_heatmaps([item], tmp_path / "maps.png", threshold=0.5).exists()
