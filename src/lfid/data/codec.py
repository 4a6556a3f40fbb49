"""The sample store's frame codec: exact, and about 280x smaller than raw.

A sample's frames are uint8 colour indices (T, R, R). Stored raw, PHYRE-B
at the paper's presets would take about 450 GB (2,500 tasks x ~2,000 first
frames x 50 KB, plus ~200 clips x 8 frames each). Palette scenes are mostly
flat colour, and a task's samples share one scene: each sample is stored as
its difference (mod 256) from a reference (frame 0 from the task's
reference frame, frame t from frame t - 1), zlib-compressed on its own so
that any sample reads back without its neighbours.

Measured at 224 px on 9 templates (benchmarks/bench_store.py has the
figures): zlib level 6 gives 177 B per first frame and 1,380 B per 8-frame
clip (284x, 291x); without the differences 268 B and 2,869 B; level 9 is
15 % smaller and 3x slower to write; level 1 2.4x larger. Rendering first
frames on the fly from (task, action) instead would save disk the codec no
longer needs saved, at the cost of a simulator in every loader worker.
"""

from __future__ import annotations

import zlib

import numpy as np

LEVEL = 6
# What a dry run's plan assumes (raw bytes / stored bytes): well under the
# ratios measured at 224 px, so plans overestimate the disk they need.
PLANNING_RATIO = 100


def encode_reference(reference: np.ndarray) -> bytes:
    """A task's reference frame uint8 (R, R) -> bytes."""
    return zlib.compress(reference.tobytes(), LEVEL)


def decode_reference(blob: bytes, size: int) -> np.ndarray:
    return np.frombuffer(zlib.decompress(blob), np.uint8).reshape(size, size)


def encode(frames: np.ndarray, reference: np.ndarray) -> bytes:
    """uint8 (T, R, R) frames -> bytes, relative to ``reference`` (R, R)."""
    deltas = np.empty_like(frames)
    deltas[0] = frames[0] - reference  # uint8 arithmetic wraps: differences mod 256
    deltas[1:] = frames[1:] - frames[:-1]
    return zlib.compress(deltas.tobytes(), LEVEL)


def decode_into(blob: bytes, reference: np.ndarray, out: np.ndarray) -> None:
    """Decode bytes from ``encode`` into ``out`` uint8 (keep, R, R): the
    first ``keep`` frames, byte-identical to what was encoded (only their
    bytes are decompressed; no other array is allocated)."""
    wanted = out.size
    raw = zlib.decompressobj().decompress(blob, wanted)
    if len(raw) != wanted:
        raise ValueError(f"a stored sample holds {len(raw)} bytes, {wanted} were asked for")
    deltas = np.frombuffer(raw, np.uint8).reshape(out.shape)
    # Frame by frame, each add over one cached frame: np.cumsum along axis 0
    # took 3.6x as long for a synthetic 224 px 8-frame clip (1.03 ms against 0.29 ms,
    # zlib itself 0.24 ms), the loader's main cost for clips.
    np.add(deltas[0], reference, out=out[0])
    for t in range(1, len(out)):
        np.add(out[t - 1], deltas[t], out=out[t])


def decode(blob: bytes, reference: np.ndarray, keep: int) -> np.ndarray:
    """bytes from ``encode`` -> uint8 (keep, R, R) (see ``decode_into``)."""
    size = reference.shape[-1]
    out = np.empty((keep, size, size), np.uint8)
    decode_into(blob, reference, out)
    return out
