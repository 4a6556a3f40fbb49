"""PHYRE frames: colour indices, the palette, and downsampling that keeps
every object visible.

Like ``protocol.py``, this file is imported by both sides: the workers
downsample frames before sending them (1/16 of the bytes at 64 px, and the
work spread over the workers), and the main environment uses the same
function and palette. It stays Python 3.9 syntax with numpy only.

Frames are uint8 colour indices (row 0 = bottom of the scene). Nearest-
neighbour resizing drops thin bars and small balls (a 2-px radius ball is 1
px wide at 64 px); here each output pixel takes, among the input pixels of its
block, the colour of highest priority: the red action ball first, then the
other bodies (see PRIORITY), and background last. An object then
vanishes only where a higher-priority object shares every block with it.
"""

import numpy as np

SCENE_SIZE = 256
# phyre.vis.WAD_COLORS (pinned by a test): white, red, green, blue, purple,
# gray, black, light red.
PALETTE = np.array([
    [255, 255, 255], [243, 79, 70], [107, 206, 187], [24, 119, 242],
    [75, 74, 164], [185, 202, 210], [0, 0, 0], [252, 223, 227],
], dtype=np.uint8)
# The palette as float RGB in [0, 1], (8, 3): what models see.
PALETTE_FLOAT = PALETTE.astype(np.float32) / 255.0
COLOUR_NAMES = ("white", "red", "green", "blue", "purple", "gray", "black", "light red")
# Which colour wins a block, highest first: red ball, green goal, blue and gray
# dynamic bodies, black static bodies, purple static goal, light red, white.
# Purple comes after black: goal floors and jars are large, while template
# 00013 puts small black pieces on a purple floor. On 500 initial scenes (every
# 5th task of each template) this order loses no object at 64 px; purple above
# black lost 5 of 3,492.
PRIORITY = (1, 2, 3, 5, 6, 4, 7, 0)
# For each set of colours present in a block (a bit mask, bit c for colour c),
# the colour that wins it.
_WINNER_OF_MASK = np.zeros(256, np.uint8)
for _mask in range(1, 256):
    _WINNER_OF_MASK[_mask] = next(c for c in PRIORITY if _mask >> c & 1)


# The winner of a block of two pixels with colours a and b: _WINNER_OF_PAIR[a, b].
_RANK = np.empty(len(PRIORITY), np.intp)
_RANK[list(PRIORITY)] = np.arange(len(PRIORITY))
_WINNER_OF_PAIR = np.array([[a if _RANK[a] <= _RANK[b] else b for b in range(len(PRIORITY))]
                            for a in range(len(PRIORITY))], np.uint8)


def block_starts(source, size):
    """First input index of each of ``size`` blocks tiling ``source`` pixels."""
    return np.floor(np.arange(size) * source / size).astype(np.intp)


def _or_periodic(bits, size, axis, period_in, period_out):
    """``_or_blocks`` where the blocks repeat every ``period_in`` input pixels
    (``period_out`` blocks each), e.g. 256 -> 224 is 32 groups of 8 -> 7: a
    few slice-wise ORs over a reshaped view instead of ``reduceat`` (which
    walks the blocks one by one), with the very same blocks."""
    source = bits.shape[axis]
    groups = source // period_in
    starts = list(block_starts(period_in, period_out)) + [period_in]
    if axis == -1:
        view = bits.reshape(bits.shape[:-1] + (groups, period_in))
        pick = lambda j: view[..., j]  # noqa: E731
        out = np.empty(bits.shape[:-1] + (groups, period_out), bits.dtype)
        put = lambda j: out[..., j]  # noqa: E731
    else:
        view = bits.reshape(bits.shape[:-2] + (groups, period_in, bits.shape[-1]))
        pick = lambda j: view[..., j, :]  # noqa: E731
        out = np.empty(bits.shape[:-2] + (groups, period_out, bits.shape[-1]), bits.dtype)
        put = lambda j: out[..., j, :]  # noqa: E731
    for j in range(period_out):
        target = put(j)
        np.copyto(target, pick(starts[j]))
        for i in range(starts[j] + 1, starts[j + 1]):
            target |= pick(i)
    if axis == -1:
        return out.reshape(bits.shape[:-1] + (size,))
    return out.reshape(bits.shape[:-2] + (size, bits.shape[-1]))


def _winner_of_pairs(first, second):
    """The higher-priority colour of two uint8 colour-index arrays, pixel by
    pixel: one uint8 index first * 8 + second (< 64) into a flat table, which
    costs a fifth of a two-array fancy index."""
    index = np.left_shift(first, 3)
    index |= second
    return np.take(_WINNER_OF_PAIR.reshape(-1), index, mode="clip")


def _first_of_each_group(view, count, axis):
    """The first ``count`` pixels of each group of ``view``'s ``axis`` (the
    group axis, -1 or -2), as a new C-contiguous array. Along the last axis
    each group's pixels are read as one ``count``-byte item, which numpy
    copies 3x faster than a slice with ``count`` bytes at its inner end."""
    if axis == -2:
        return view[..., :count, :].copy()
    items = np.ndarray(shape=view.shape[:-1], dtype="V%d" % count, buffer=view,
                       strides=view.strides[:-1])
    return items.copy().view(np.uint8).reshape(view.shape[:-1] + (count,))


def _pick_pairs(frames, size, axis):
    """Downsample one axis (-2 or -1) of C-contiguous colour indices where
    every block is one or two pixels (size >= source / 2) and the blocks repeat
    with a short period, as 256 -> 224 (32 groups of 8 -> 7: six single
    pixels, then one pair): each output pixel is its block's first pixel, and
    a pair's is the higher-priority colour of its two. Priority is a total
    order, so rows, then columns give the winner of each 2 x 2 block, exactly
    as the bit masks do; but only the pairs (1 in 7 at 224 px) are looked up,
    and no mask arrays are made (benchmarks/bench_downsample.py has the
    rates)."""
    source = frames.shape[axis]
    common = int(np.gcd(source, size))
    period_in, period_out = source // common, size // common
    starts = block_starts(period_in, period_out)
    pairs = np.flatnonzero(np.diff(np.append(starts, period_in)) == 2)
    if axis == -1:
        view = frames.reshape(frames.shape[:-1] + (common, period_in))
        at = lambda array, j: array[..., j]  # noqa: E731
    else:
        view = frames.reshape(frames.shape[:-2] + (common, period_in, frames.shape[-1]))
        at = lambda array, j: array[..., j, :]  # noqa: E731
    if np.array_equal(starts, np.arange(period_out)):
        out = _first_of_each_group(view, period_out, axis)
    else:
        out = np.take(view, starts, axis=axis)
    for j in pairs:
        at(out, j)[...] = _winner_of_pairs(at(out, j), at(view, starts[j] + 1))
    if axis == -1:
        return out.reshape(frames.shape[:-1] + (size,))
    return out.reshape(frames.shape[:-2] + (size, frames.shape[-1]))


def _pairs_only(source, size):
    """True where every block of ``source`` -> ``size`` is 1 or 2 pixels and
    the pattern repeats within 16 pixels (256 -> 224 and 160, not 64 or 100)."""
    if size * 2 < source or source % size == 0:
        return False
    return source // int(np.gcd(source, size)) <= 16


def _or_blocks(bits, size, axis):
    """Bitwise OR over blocks of ``axis`` (-2 or -1), ``size`` blocks."""
    source = bits.shape[axis]
    if source % size:
        common = int(np.gcd(source, size))
        period_in, period_out = source // common, size // common
        # The block starts floor(i * source / size) repeat with this period.
        if period_in <= 16:
            return _or_periodic(bits, size, axis, period_in, period_out)
        return np.bitwise_or.reduceat(bits, block_starts(source, size), axis=axis)
    k = source // size
    if axis == -1:
        view = bits.reshape(bits.shape[:-1] + (size, k))
        parts = [view[..., j] for j in range(k)]
    else:
        view = bits.reshape(bits.shape[:-2] + (size, k, bits.shape[-1]))
        parts = [view[..., j, :] for j in range(k)]
    out = parts[0].copy()
    for part in parts[1:]:  # k slice-wise ORs: ~20x faster than a reduce over an inner axis
        out |= part
    return out


def _into(out, array):
    """``array``, or a copy of it in ``out`` where ``out`` is given."""
    if out is None:
        return array
    np.copyto(out, array)
    return out


def downsample(frames, size, out=None):
    """uint8 (..., 256, 256) colour indices -> uint8 (..., size, size).

    Each output pixel covers a block of 1-2 (224 px) or 4 (64 px) input pixels
    per side and takes the highest-priority colour present in it: the blocks'
    colour sets are ORed as bit masks, then one small table picks the winner.

    out: optional uint8 (..., size, size) array to write into (the workers
        reuse one buffer, so that no reply's frames need fresh memory).
    """
    frames = np.asarray(frames)
    source = frames.shape[-1]
    if frames.shape[-2] != source:
        raise ValueError("frames must be square, got %s" % (frames.shape,))
    if not 1 <= size <= source:
        raise ValueError("size must be between 1 and %d, got %s" % (source, size))
    if size == source:
        return frames.astype(np.uint8, copy=True) if out is None else _into(out, frames)
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    if _pairs_only(source, size):
        return _into(out, _pick_pairs(_pick_pairs(frames, size, -2), size, -1))
    bits = np.left_shift(np.ones((), np.uint8), frames)
    masks = _or_blocks(_or_blocks(bits, size, -2), size, -1)
    # mode="clip": masks are always < 256, and "raise" would buffer the output.
    return np.take(_WINNER_OF_MASK, masks, out=out, mode="clip")


def to_rgb(frames):
    """uint8 colour indices (...) -> uint8 RGB (..., 3), as stored (row 0 at
    the bottom); flip rows (``[..., ::-1, :, :]``) to display."""
    return PALETTE[np.asarray(frames)]
