"""Sample datasets and torch datasets, built from the real simulator."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from lfid.data.build import DataConfig, balance_table, build_dataset, choose_actions
from lfid.locks import LOCKS
from lfid.sim.clips import pad_rollout
from lfid.data.cache import StatusCache, build_status_cache
from lfid.data.dataset import BalancedSampler, PhyreSamples, collate_batch, frames_to_tensor
from lfid.sim.frames import PALETTE, downsample
from lfid.report.samples import write_sample_grid
from lfid.errors import LfidError
from lfid.tasks import standard_actions

ACTIONS = 400


@pytest.fixture(scope="module")
def data_tasks(fold0):
    return tuple(sorted(next(t for t in fold0.train if t.startswith(p))
                        for p in ("00000", "00002", "00012", "00021")))


@pytest.fixture(scope="module")
def status_cache(pool, tmp_path_factory, data_tasks):
    cache = StatusCache(tmp_path_factory.mktemp("status"), ACTIONS, create=True)
    build_status_cache(cache, data_tasks, pool, progress=False)
    return cache


def _config(tasks, **kwargs):
    base = dict(split="train", tasks=tasks, num_actions=ACTIONS, positives=3, negatives=4,
                resolution=64, frames=4)
    return DataConfig(**{**base, **kwargs})


@pytest.fixture(scope="module")
def native(pool, cache_dir, status_cache, data_tasks, tmp_path_factory):
    """A dataset at 256 px (no downsampling), 4 frames."""
    root = tmp_path_factory.mktemp("native")
    build_dataset(_config(data_tasks, resolution=256), root, status_cache, pool,
                  progress=False)
    return root


def test_labels_match_statuses_and_frames_match_the_simulator(native, status_cache, phyre_direct):
    data = PhyreSamples(native, mode="clip", num_frames=4)
    tasks = [data.task_id(i) for i in range(len(data))]
    statuses = np.array([status_cache.statuses(t)[a] for t, a in zip(tasks, data.action_index)])
    assert set(statuses.tolist()) <= {-1, 1}, "only valid actions are chosen"
    np.testing.assert_array_equal(data.labels, (statuses == 1).astype(np.float32))
    np.testing.assert_array_equal(data.actions, standard_actions(ACTIONS)[data.action_index])
    truth = phyre_direct(task_ids=tasks, actions=data.actions.tolist(), stride=60)
    rollouts = np.split(truth["frames"], np.cumsum(truth["lengths"])[:-1])
    frames = data.colour_frames(range(len(data)))
    for i, expected in enumerate(rollouts):
        np.testing.assert_array_equal(frames[i], pad_rollout(expected, 4))


def test_per_task_choice_and_balance_report(native, status_cache, data_tasks):
    manifest = PhyreSamples(native).manifest
    for task_id in data_tasks:
        statuses = status_cache.statuses(task_id)
        counts = manifest["counts"][task_id]
        assert counts["positives"] == min(3, int((statuses == 1).sum()))
        assert counts["negatives"] == min(4, int((statuses == -1).sum()))
    assert "00021" in balance_table(manifest)
    assert manifest["samples"] == manifest["positives"] + manifest["negatives"]


def test_choice_is_seeded():
    statuses = np.random.default_rng(0).choice([-1, 0, 1], size=500, p=[0.6, 0.3, 0.1])
    config = DataConfig(positives=5, negatives=5)
    first = choose_actions(statuses, config, "00000:000")
    assert np.array_equal(first, choose_actions(statuses, config, "00000:000"))
    assert not np.array_equal(first, choose_actions(statuses, DataConfig(positives=5, negatives=5,
                                                                         seed=1), "00000:000"))


def test_clip_padding_rule():
    rollout = np.arange(3)[:, None, None] * np.ones((3, 2, 2), np.uint8)
    padded = pad_rollout(rollout, 5)
    assert padded.shape == (5, 2, 2) and (padded[2:] == 2).all()
    np.testing.assert_array_equal(pad_rollout(rollout, 2), rollout[:2])


def _task_files(root):
    """The stored samples (the builders' locks in .locks/ are not data)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.parent.parent.name.startswith("a") and p.name != "config.json"
            and LOCKS not in p.parts}


def test_sharded_and_resumed_builds_give_identical_bytes(pool, cache_dir, status_cache, data_tasks,
                                                         tmp_path):
    config = _config(data_tasks)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    build_dataset(config, whole, status_cache, pool, progress=False)
    assert build_dataset(config, parts, status_cache, pool, shard=(0, 2),
                         progress=False) is None  # shard 1's tasks still missing: no manifest yet
    assert not (parts / "manifest.json").exists()
    assert len(list(parts.glob("samples/*/*/meta.json"))) == 2
    build_dataset(config, parts, status_cache, pool, shard=(1, 2), progress=False)
    files = _task_files(whole / "samples")
    assert len(files) == 4 * 7 and files == _task_files(parts / "samples")
    # An interrupted build: one task gone, no manifest; running again restores it.
    victim = next((whole / "samples").glob("*/00012-*"))
    before = (victim / "frames.bin").read_bytes()
    for path in victim.iterdir():
        path.unlink()
    victim.rmdir()
    (whole / "manifest.json").unlink()
    build_dataset(config, whole, status_cache, pool, progress=False)
    assert (victim / "frames.bin").read_bytes() == before
    with pytest.raises(LfidError, match="another config"):
        build_dataset(_config(data_tasks, positives=1), whole, status_cache, pool,
                      progress=False)


def test_datasets_share_the_tasks_of_one_store(pool, cache_dir, status_cache, data_tasks,
                                               tmp_path):
    """A dataset of other tasks (another split, setup or fold would list
    them) reuses what the store holds and builds only what it lacks; the
    samples read back the same through either dataset."""
    store = tmp_path / "samples"
    first = build_dataset(_config(data_tasks[:3]), tmp_path / "a", status_cache, pool,
                          progress=False, samples_root=store)
    built = {p: p.stat().st_mtime_ns for p in store.rglob("meta.json")}
    assert len(built) == 3
    second = build_dataset(_config(data_tasks[1:], eval_setup="ball_cross_template"),
                           tmp_path / "b", status_cache, pool, progress=False,
                           samples_root=store)
    after = {p: p.stat().st_mtime_ns for p in store.rglob("meta.json")}
    assert len(after) == 4 and all(after[p] == built[p] for p in built)  # 1 task built, 2 reused
    assert (tmp_path / "a" / first["samples_dir"]).resolve() == \
        (tmp_path / "b" / second["samples_dir"]).resolve()  # one store, two datasets
    a, b = PhyreSamples(tmp_path / "a", mode="clip", num_frames=4), \
        PhyreSamples(tmp_path / "b", mode="clip", num_frames=4)
    shared = data_tasks[1]
    rows_a = [i for i in range(len(a)) if a.task_id(i) == shared]
    rows_b = [i for i in range(len(b)) if b.task_id(i) == shared]
    np.testing.assert_array_equal(a.colour_frames(rows_a), b.colour_frames(rows_b))
    np.testing.assert_array_equal(a.actions[rows_a], b.actions[rows_b])


def test_the_store_is_compact_and_reads_back_exactly(native, tmp_path):
    """Colour-index frames take a small share of their raw bytes, and any
    subset of samples, in any order, with any number of frames, reads back
    as stored."""
    from lfid.data import codec

    manifest = PhyreSamples(native).manifest
    assert manifest["stored_bytes"] * 20 < manifest["raw_bytes"], manifest["stored_bytes"]
    full = PhyreSamples(native, mode="clip", num_frames=4)
    everything = full.colour_frames(range(len(full)))
    order = np.random.default_rng(0).permutation(len(full))[:9]
    np.testing.assert_array_equal(full.colour_frames(order), everything[order])
    two = PhyreSamples(native, mode="clip", num_frames=2)
    np.testing.assert_array_equal(two.colour_frames(order), everything[order, :2])
    reference = everything[0, 0]
    for clip in everything[:5]:
        np.testing.assert_array_equal(codec.decode(codec.encode(clip, reference), reference, 4),
                                      clip)
    # The first frame is stored against the task's reference: a clip that
    # stands still on it costs less than against a blank (277 against 581 bytes).
    still = np.stack([reference] * 4)
    assert len(codec.encode(still, reference)) < len(codec.encode(still, np.zeros_like(reference)))


def test_corrupt_or_truncated_tasks_are_named(pool, cache_dir, status_cache, data_tasks, tmp_path):
    build_dataset(_config(data_tasks), tmp_path, status_cache, pool, progress=False)
    task = next((tmp_path / "samples").glob("*/00012-*"))
    frames = task / "frames.bin"
    data = bytearray(frames.read_bytes())
    data[-1] ^= 0xFF
    frames.write_bytes(bytes(data))
    with pytest.raises(LfidError, match=f"{task.name}/frames.bin is missing or corrupt"):
        PhyreSamples(tmp_path)
    frames.write_bytes(bytes(data[:len(data) // 2]))
    with pytest.raises(LfidError, match=f"{task.name} does not hold the"):
        PhyreSamples(tmp_path, verify=False)
    frames.write_bytes(bytes(data))
    (task / "meta.json").write_text((task / "meta.json").read_text().replace('"samples"',
                                                                             ' "samples"'))
    with pytest.raises(LfidError, match="was rebuilt after this dataset's manifest"):
        PhyreSamples(tmp_path)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(LfidError, match="no complete dataset"):
        PhyreSamples(tmp_path)


def test_thin_objects_survive_downsampling(pool, fold0):
    """Every connected object of a real scene (25 templates, with the smallest
    ball the action space allows) keeps at least one pixel at 64 px and at
    the paper's 224 px (blocks of 1-2 px in a fixed 8 -> 7 pattern)."""
    from lfid.sim.frames import block_starts

    tasks = [next(t for t in fold0.train if t.startswith(f"{k:05d}")) for k in range(25)]
    smallest_balls = np.array([[0.3, 0.9, 0.0], [0.7, 0.8, 0.0], [0.5, 0.95, 0.0]], np.float32)
    first = pool.first_frames([t for t in tasks for _ in smallest_balls],
                              np.tile(smallest_balls, (len(tasks), 1)))
    frames = np.concatenate([pool.initial_scenes(tasks), first.frames[first.valid]])
    assert (first.frames[first.valid] == 1).sum(axis=(1, 2)).min() <= 16, "tiny balls included"
    for size in (64, 224):
        block_of = np.searchsorted(block_starts(256, size), np.arange(256), side="right") - 1
        small = downsample(frames, size)
        lost = 0
        for frame, low in zip(frames, small):
            for colour in range(1, 7):
                labels, count = ndimage.label(frame == colour)
                for component in range(1, count + 1):
                    rows, cols = np.nonzero(labels == component)
                    if not (low[block_of[rows], block_of[cols]] == colour).any():
                        lost += 1
        assert lost == 0, f"{lost} objects lost at {size} px"


def test_palette_is_phyres(phyre_direct):
    np.testing.assert_array_equal(PALETTE, phyre_direct(palette=True)["palette"])


def test_torch_dataset_modes_loader_and_augmentation(native):
    image = PhyreSamples(native, mode="image")
    x, y = image[0]
    assert x.shape == (3, 256, 256) and x.dtype == torch.float32 and 0 <= x.min() <= x.max() <= 1
    assert y.item() in (0.0, 1.0)
    clip = PhyreSamples(native, mode="clip", num_frames=2)
    assert clip[0][0].shape == (2, 3, 256, 256)
    torch.testing.assert_close(clip[0][0][0], x)
    loader = torch.utils.data.DataLoader(clip, batch_size=5, collate_fn=collate_batch)
    xb, yb = next(iter(loader))
    assert xb.shape == (5, 2, 3, 256, 256) and yb.shape == (5,)
    flipped = PhyreSamples(native, mode="image", augment=True, seed=3)
    draws = flipped._flips(range(len(flipped)))
    assert 0 < draws.sum() < len(flipped)
    i = int(torch.nonzero(draws)[0])
    torch.testing.assert_close(flipped[i][0], image[i][0].flip(-1))
    torch.testing.assert_close(flipped[i][0], PhyreSamples(native, augment=True, seed=3)[i][0])
    with pytest.raises(LfidError, match="num_frames must be from 1 to 4"):
        PhyreSamples(native, mode="clip", num_frames=8)


def test_balanced_sampler():
    labels = np.array([1] * 5 + [0] * 95, np.float32)
    sampler = BalancedSampler(labels, seed=0)
    indices = np.array(list(sampler))
    assert len(indices) == 100 and (labels[indices] == 1).sum() == 50
    assert np.array_equal(indices, np.array(list(BalancedSampler(labels, seed=0))))
    sampler.set_epoch(1)
    assert not np.array_equal(indices, np.array(list(sampler)))
    # Two DDP ranks take the two halves of the same epoch, in order.
    halves = [list(BalancedSampler(labels, seed=0, rank=r, world_size=2)) for r in range(2)]
    assert halves[0] + halves[1] == indices.tolist()
    with pytest.raises(LfidError, match="both solved and unsolved"):
        BalancedSampler(np.zeros(10))


def test_phyres_draws_make_every_batch_exactly_half_solved():
    """PHYRE's DQN batches: 4 + 4 of 8, each half with replacement; the
    epoch-balanced order (the default) is balanced only over the epoch."""
    from lfid.train import epoch_batches

    labels = np.array([1] * 3 + [0] * 97, np.float32)
    draws = BalancedSampler(labels, seed=0, draws_per_batch=8).epoch_indices()
    batches = epoch_batches(draws, 8)
    assert len(batches) == 12 and all((labels[b] == 1).sum() == 4 for b in batches)
    assert len(set(draws[labels[draws] == 1])) <= 3                  # drawn with replacement
    epoch = epoch_batches(BalancedSampler(labels, seed=0).epoch_indices(), 8)
    assert any((labels[b] == 1).sum() != 4 for b in epoch)


def test_sample_grid_png(native, tmp_path):
    path = write_sample_grid(native, tmp_path / "grid.png", rows=4)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


@pytest.mark.parametrize("size", [64, 100, 160, 224])
def test_downsample_picks_the_highest_priority_colour_of_each_block(size):
    from lfid.sim.frames import PRIORITY, block_starts

    frame = np.random.default_rng(size).choice(8, size=(256, 256), p=[.9] + [.1 / 7] * 7)
    edges = list(block_starts(256, size)) + [256]
    expected = np.zeros((size, size), np.uint8)
    for i in range(size):
        for j in range(size):
            present = set(np.unique(frame[edges[i]:edges[i + 1], edges[j]:edges[j + 1]]).tolist())
            expected[i, j] = next(c for c in PRIORITY if c in present)
    np.testing.assert_array_equal(downsample(frame.astype(np.uint8), size), expected)


def test_the_device_palette_lookup_equals_the_numpy_one(native):
    from lfid.data.loader import gather_rgb, palette_on

    data = PhyreSamples(native, mode="clip", num_frames=4)
    frames, _ = data.index_batch(list(range(min(16, len(data)))))
    torch.testing.assert_close(gather_rgb(torch.from_numpy(frames), palette_on(torch.device("cpu"))),
                               frames_to_tensor(frames), rtol=0, atol=0)


@pytest.mark.parametrize("mode", ["image", "clip"])
def test_loader_workers_deliver_the_same_batches(native, mode):
    """uint8 batches from 2 DataLoader processes, mirrored there, equal the
    dataset's own float batches, in order."""
    from lfid.data.loader import device_batches

    data = PhyreSamples(native, mode=mode, num_frames=4 if mode == "clip" else 1, augment=True,
                        seed=3)
    batches = [np.arange(s, min(s + 8, len(data))) for s in range(0, len(data), 8)][:5]
    for workers in (0, 2):
        got = list(device_batches(data, batches, torch.device("cpu"), workers))
        assert len(got) == len(batches)
        for (x, y), rows in zip(got, batches):
            want_x, want_y = data.__getitems__(rows)
            assert torch.equal(x, want_x) and torch.equal(y, want_y)


def test_near_solved_draws_are_labelled_and_rendered_by_the_simulator(
        pool, cache_dir, status_cache, data_tasks, phyre_direct, tmp_path):
    plain = _config(data_tasks, resolution=256)
    near = _config(data_tasks, resolution=256, near_solved=12, near_sigma=0.02)
    assert "near_solved" not in plain.to_json() and "near_sigma" not in plain.to_json(), \
        "datasets built before near-solved draws keep their names"
    build_dataset(near, tmp_path, status_cache, pool, progress=False)
    data = PhyreSamples(tmp_path, mode="clip", num_frames=4)
    drawn = data.action_index == -1
    assert drawn.any() and (~drawn).any()
    tasks = [data.task_id(i) for i in np.flatnonzero(drawn)]
    solvers = {t: standard_actions(ACTIONS)[status_cache.statuses(t) == 1] for t in set(tasks)}
    assert all(len(solvers[t]) for t in tasks), "only tasks with a solved action get draws"
    for task_id, action in zip(tasks, data.actions[drawn]):
        nearest = np.abs(solvers[task_id] - action).max(axis=1).min()
        assert nearest < 0.02 * 6, "each draw lies near one of the task's solved actions"
    truth = phyre_direct(task_ids=tasks, actions=data.actions[drawn].tolist(), stride=60)
    assert set(truth["statuses"].tolist()) <= {-1, 1}, "invalid draws are dropped"
    np.testing.assert_array_equal(data.labels[drawn], (truth["statuses"] == 1).astype(np.float32))
    rollouts = np.split(truth["frames"], np.cumsum(truth["lengths"])[:-1])
    frames = data.colour_frames(np.flatnonzero(drawn))
    for got, expected in zip(frames, rollouts):
        np.testing.assert_array_equal(got, pad_rollout(expected, 4))
    assert data.labels[drawn].mean() > 0.2, "draws near solutions solve far above the ~1 % rate"
    again = tmp_path / "again"
    build_dataset(near, again, status_cache, pool, progress=False)
    np.testing.assert_array_equal(PhyreSamples(again, mode="image").actions, data.actions)
