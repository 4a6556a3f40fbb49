"""The pool's recycled reply buffers: reused only once every view is gone."""

from __future__ import annotations

import gc

import numpy as np

from lfid.sim.recycle import MIN_BYTES, ReplyBuffers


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
