"""The pool's recycled reply buffers: reused only once every view is gone."""

from __future__ import annotations

import gc

import numpy as np

from lfid.sim.protocol import BulkArea
from lfid.sim.recycle import MIN_BYTES, ReplyBuffers, SharedReplies


def test_a_buffer_is_reused_only_after_its_last_view_is_gone():
    buffers = ReplyBuffers()
    first = buffers.empty((4, 512, 1024), np.uint8)
    first[:] = 7
    pieces = np.split(first, [1, 3])          # what SimulatorPool.rollouts hands out
    strided = pieces[1][:, ::2]
    del first, pieces
    gc.collect()
    assert buffers.spare_bytes() == 0, "a live view keeps its buffer"
    second = buffers.empty((4, 512, 1024), np.uint8)
    second[:] = 1
    assert (strided == 7).all() and buffers.reused == 0
    del strided, second
    gc.collect()
    assert buffers.spare_bytes() >= 2 * 4 * 512 * 1024
    third = buffers.empty((1, 512, 1024), np.float32)    # any dtype, a fitting spare
    assert buffers.reused == 1 and third.shape == (1, 512, 1024) and third.flags.writeable


def test_small_arrays_and_the_spare_limit():
    buffers = ReplyBuffers(keep_bytes=3 * MIN_BYTES)
    small = buffers.empty((10,), np.int8)
    assert small.base is None, "small arrays are plain numpy ones"
    arrays = [buffers.empty((MIN_BYTES,), np.uint8) for _ in range(5)]
    del arrays
    gc.collect()
    assert buffers.spare_bytes() <= 3 * MIN_BYTES
    buffers.clear()
    assert buffers.spare_bytes() == 0


def test_shared_replies_view_the_area_until_their_last_view_is_gone(tmp_path):
    BulkArea.create(tmp_path / "bulk", 8 << 20)
    bulk = BulkArea(tmp_path / "bulk")
    replies = SharedReplies(bulk, ReplyBuffers(), keep_free=2 << 20)
    region = replies.reserve(3 << 20)  # as a request's bound
    assert region == [0, 3 << 20] and replies.free_bytes() == 5 << 20
    frames = bulk.view(0, np.uint8, (16, 256, 256))  # what the worker wrote
    frames[:] = 3
    settled = replies.settle(region, {"frames": frames, "valid": np.ones(16, bool)})
    assert replies.free_bytes() == 7 << 20, "the unused tail is free at once"
    assert bulk.offset_of(settled["frames"]) == 0, "handed out in place"
    pieces = np.split(settled["frames"], [5])   # what SimulatorPool.rollouts hands out
    del settled, frames
    gc.collect()
    assert replies.free_bytes() == 7 << 20, "a live view keeps its region"
    assert (pieces[1] == 3).all()
    del pieces
    gc.collect()
    assert replies.free_bytes() == 8 << 20 and replies.reserve(8 << 20) == [0, 8 << 20]


def test_shared_replies_copy_out_when_the_area_runs_short(tmp_path):
    BulkArea.create(tmp_path / "bulk", 8 << 20)
    bulk = BulkArea(tmp_path / "bulk")
    replies = SharedReplies(bulk, ReplyBuffers(), keep_free=2 << 20)
    held = replies.reserve(5 << 20)                 # a consumer keeps these
    region = replies.reserve(2 << 20)
    reply = bulk.view(region[0], np.uint8, (2 << 20,))
    reply[:] = 9
    settled = replies.settle(region, {"frames": reply})
    assert replies.copied == 1 and bulk.offset_of(settled["frames"]) is None
    assert (settled["frames"] == 9).all() and replies.free_bytes() == 3 << 20
    replies.release(*held)
    assert replies.reserve(8 << 20) == [0, 8 << 20], "released regions merge"
