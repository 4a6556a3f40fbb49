"""Dynamics with a controlled error, for exp5: simulator clips made wrong on
purpose, by a chosen amount, so that AUCCESS can be read against dynamics
error between perfect dynamics (GD) and none (the same model on the first
frame alone).

Two families, four kinds:

- ``perturb`` (physically consistent): frames 1.. are the true rollout of a
  *neighbouring action*: the ball's x, y and radius each moved by N(0, sigma)
  (sigma a fraction of the action space, clipped to [0, 1]), while frame 0
  stays the true first frame. The future is a real one, just not this
  action's, so what it costs depends on how wide the task's solving regions
  are as much as on the error: a wide region's neighbour has the same
  outcome. A perturbed action that PHYRE calls invalid (the ball overlaps a
  body) is drawn again, up to ``MAX_DRAWS`` times, then the true action is
  used.
- ``blur`` (visual, like a pixel predictor's washed-out frames): in frame t
  each colour's mask is blurred with a Gaussian of width ``level * t`` of the
  image side (scipy.ndimage.gaussian_filter), and each pixel takes the colour
  whose blurred mask is largest there (ties: the lower colour index). That is
  the Gaussian blur of the frame re-quantised to the palette: thin bodies
  thin out or vanish, as they fade in a blurred prediction.
- ``displace`` (visual): each moving body of frame t (a connected component
  of a moving colour: red, green, blue or gray; scipy.ndimage.label) is
  shifted by ``level * t`` of the image side, in a direction drawn per
  sample, colour and the body's rank among that colour's bodies by position
  (so a body keeps its direction while the bodies keep their order). Bodies
  of one colour that touch are one component and move together.
- ``still`` (no motion at all, the far end of the axis): frames 1.. repeat
  frame 0. Its level is 1 (0 is the identity, as for every kind).

Frames stay palette images (uint8 colour indices, ``lfid.sim.frames``) from
the store to the model's first layer, as every other cell's do, so degraded
clips go through the same datasets, loaders and scorers, and every rung's
error is measured on palette frames the same way.

Every draw is seeded by (seed, task, action index), so a sample is degraded
the same way whatever the batching, sharding or order. Level 0 is the
identity: byte-identical to the true clip.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.sim.protocol import UNKNOWN_STATUS as UNKNOWN
from lfid.sim.clips import pad_rollouts, rollout_clips
from lfid.sim.frames import PALETTE_FLOAT

KINDS = ("perturb", "blur", "displace", "still")
FAMILIES = {"perturb": "physical", "blur": "visual", "displace": "visual", "still": "none"}
MAX_DRAWS = 10
# Colour indices of the bodies that move (lfid.sim.frames.COLOUR_NAMES), in
# the order they are painted when displaced: the red ball last, on top.
MOVING_COLOURS = (5, 3, 2, 1)
_KIND_CODE = {kind: i for i, kind in enumerate(KINDS)}


@dataclass(frozen=True)
class Degradation:
    """One rung of the ladder. Validated on creation.

    kind: perturb | blur | displace.
    level: perturb: sigma, a fraction of the action space; blur and
        displace: width / offset per second, a fraction of the image side;
        still: 1 (frames 1.. repeat frame 0).
    seed: seeds every draw (with the task and action index).
    """

    kind: str
    level: float
    seed: int = 0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise LfidError(f"Unknown degradation {self.kind!r}; choose one of {', '.join(KINDS)}.")
        if isinstance(self.level, bool) or not isinstance(self.level, (int, float)) \
                or not 0 <= self.level <= 1:
            raise LfidError(f"A {self.kind} level must be a number from 0 to 1, got {self.level!r}.")
        if self.kind == "still" and self.level not in (0, 1):
            raise LfidError(f"A still rung repeats frame 0, so its level is 1 (or 0, the "
                            f"identity), got {self.level!r}.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise LfidError(f"A degradation seed must be a non-negative integer, got {self.seed!r}.")

    def to_json(self) -> dict:
        return {**asdict(self), "level": float(self.level)}

    @property
    def family(self) -> str:
        return FAMILIES[self.kind]

    def rng(self, task_id: str, action_index: int) -> np.random.Generator:
        """The generator of one sample."""
        return np.random.default_rng([self.seed, _KIND_CODE[self.kind],
                                      zlib.crc32(task_id.encode()), int(action_index)])


def perturbed_draws(degradation: Degradation, task_ids: Sequence[str], actions: np.ndarray,
                    action_indices: Sequence[int]) -> np.ndarray:
    """float32 (MAX_DRAWS, N, D): the successive perturbed actions of each
    sample (draw k is tried when draws 0..k-1 were invalid); D is the tier's
    action width, 3 for one ball and 6 for two, each number perturbed."""
    actions = np.asarray(actions, np.float64)
    width = actions.shape[-1] if actions.ndim == 2 else 3
    noise = np.stack([degradation.rng(t, i).standard_normal((MAX_DRAWS, width))
                      for t, i in zip(task_ids, action_indices)], axis=1) \
        if len(actions) else np.zeros((MAX_DRAWS, 0, width))
    return np.clip(actions[None] + degradation.level * noise, 0.0, 1.0).astype(np.float32)


def blur_frames(clips: np.ndarray, degradation: Degradation, task_ids: Sequence[str],
                action_indices: Sequence[int]) -> np.ndarray:
    """uint8 (N, T, R, R) -> the same, frame t >= 1 blurred with a Gaussian
    of width ``level * t * R`` pixels per colour mask and re-quantised to the
    palette (frame 0 unchanged; deterministic, no draw)."""
    from scipy.ndimage import gaussian_filter

    out = clips.copy()
    colours = np.arange(len(PALETTE_FLOAT), dtype=np.uint8)[None, :, None, None]
    for start in range(0, len(clips), BLUR_CHUNK):
        part = slice(start, start + BLUR_CHUNK)
        for t in range(1, clips.shape[1]):
            width = degradation.level * t * clips.shape[-1]
            masks = (clips[part, t, None] == colours).astype(np.float32)
            # One blur over (n, colours, R, R), along the image axes only;
            # mode "nearest" extends the border, so a body by the wall keeps its weight.
            blurred = gaussian_filter(masks, sigma=(0, 0, width, width), mode="nearest")
            out[part, t] = blurred.argmax(axis=1).astype(np.uint8)
    return out


def _shift(mask: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """A (R, R) mask moved by (dy, dx) pixels; what leaves the frame is lost."""
    size = mask.shape[0]
    out = np.zeros_like(mask)
    if abs(dy) >= size or abs(dx) >= size:
        return out
    src_y = slice(max(0, -dy), size - max(0, dy))
    dst_y = slice(max(0, dy), size - max(0, -dy))
    src_x = slice(max(0, -dx), size - max(0, dx))
    dst_x = slice(max(0, dx), size - max(0, -dx))
    out[dst_y, dst_x] = mask[src_y, src_x]
    return out


BLUR_CHUNK = 64  # samples blurred at once: (64, 8, 224, 224) float32 is 100 MB
MAX_BODIES = 16  # directions drawn per colour; a colour's later bodies reuse them cyclically


def bodies(frame: np.ndarray, colour: int) -> list:
    """The (R, R) masks of ``colour``'s connected bodies in a frame (8-connected),
    ordered by their centroid (x, then y)."""
    from scipy.ndimage import center_of_mass, label

    labels, count = label(frame == colour, structure=np.ones((3, 3), bool))
    if count == 0:
        return []
    centres = center_of_mass(np.ones_like(labels), labels, range(1, count + 1))
    order = sorted(range(count), key=lambda k: (centres[k][1], centres[k][0]))
    return [labels == k + 1 for k in order]


def displace_frames(clips: np.ndarray, degradation: Degradation, task_ids: Sequence[str],
                    action_indices: Sequence[int]) -> np.ndarray:
    """uint8 (N, T, R, R) -> the same, each moving body of frame t >= 1 moved
    by ``level * t * R`` pixels in its own direction (its old pixels become
    background; frame 0 unchanged)."""
    out = clips.copy()
    n, t_len, size = clips.shape[0], clips.shape[1], clips.shape[-1]
    for s in range(n):
        angles = degradation.rng(task_ids[s], action_indices[s]).uniform(
            0, 2 * np.pi, (len(MOVING_COLOURS), MAX_BODIES))
        for t in range(1, t_len):
            distance = degradation.level * t * size
            frame = clips[s, t]
            moved = out[s, t]
            found = [bodies(frame, colour) for colour in MOVING_COLOURS]
            for masks in found:
                for mask in masks:
                    moved[mask] = 0
            for c, (colour, masks) in enumerate(zip(MOVING_COLOURS, found)):
                for k, mask in enumerate(masks):
                    angle = angles[c, k % MAX_BODIES]
                    dy = int(round(distance * np.sin(angle)))
                    dx = int(round(distance * np.cos(angle)))
                    moved[_shift(mask, dy, dx)] = colour
    return out


def still_frames(clips: np.ndarray, degradation: Degradation, task_ids: Sequence[str],
                 action_indices: Sequence[int]) -> np.ndarray:
    """uint8 (N, T, R, R) -> every frame a copy of frame 0: no motion at all."""
    return np.repeat(clips[:, :1], clips.shape[1], axis=1)


_VISUAL = {"blur": blur_frames, "displace": displace_frames, "still": still_frames}


@dataclass(frozen=True)
class DegradedClips:
    """frames: uint8 (N, T, R, R), blank where the true action is invalid.
    known: int8 (N,) statuses of the true actions that were simulated on the
        way (the visual kinds roll out the true action), 0 where it is
        invalid, ``lfid.sim.protocol.UNKNOWN_STATUS`` elsewhere.
    draws: int (N,) the perturbed draw used (perturb; MAX_DRAWS = none was
        valid and the true action was used), else zeros."""

    frames: np.ndarray
    known: np.ndarray
    draws: np.ndarray


def degraded_clips(pool, degradation: Optional[Degradation], task_ids: Sequence[str],
                   actions: np.ndarray, action_indices: Sequence[int], num_frames: int,
                   resolution: int) -> DegradedClips:
    """The clips a model on degraded dynamics sees for (task, action) pairs."""
    task_ids = list(task_ids)
    actions = np.asarray(actions, np.float32)
    count = len(task_ids)
    draws = np.zeros(count, np.int64)
    if degradation is None or degradation.level == 0 or degradation.kind != "perturb":
        clips, statuses = rollout_clips(pool, task_ids, actions, num_frames, resolution)
        if degradation is not None and degradation.level > 0:
            clips = _VISUAL[degradation.kind](clips, degradation, task_ids, action_indices)
        return DegradedClips(clips, statuses.astype(np.int8), draws)
    first = pool.first_frames(task_ids, actions, resolution=resolution)
    frames = np.zeros((count, num_frames, resolution, resolution), np.uint8)
    candidates = perturbed_draws(degradation, task_ids, actions, action_indices)
    pending = np.flatnonzero(first.valid)
    for draw in range(MAX_DRAWS + 1):
        if len(pending) == 0:
            break
        chosen = actions[pending] if draw == MAX_DRAWS else candidates[draw, pending]
        rollouts = pool.rollouts([task_ids[i] for i in pending], chosen, stride=60,
                                 max_frames=num_frames, resolution=resolution)
        ok = rollouts.statuses != 0
        frames[pending[ok]] = pad_rollouts([f for f, good in zip(rollouts.frames, ok) if good],
                                           num_frames, resolution)
        draws[pending[ok]] = draw
        pending = pending[~ok]
    frames[:, 0] = first.frames  # the true scene, as a dynamics model is given it
    known = np.where(first.valid, UNKNOWN, 0).astype(np.int8)
    return DegradedClips(frames, known, draws)


def _rgb(frames: np.ndarray) -> np.ndarray:
    return PALETTE_FLOAT[frames]


def dynamics_error(truth: np.ndarray, degraded: np.ndarray, steps: int) -> dict:
    """How far degraded clips are from the truth, on frames 1..steps-1.

    truth, degraded: uint8 (N, T, R, R) of the same samples.
    pixel_mse: the mean squared RGB error in [0, 1], measured as exp3's
        dynamics loss (paper Table 3) is for a predictor's frames 1..3.
    position_error: the mean distance between a moving body's centroid in
        the truth and in the degraded frame (per colour, over the frames and
        colours present in both), as a fraction of the image side.
    missing: the share of (frame, colour) bodies of the truth absent from
        the degraded frame (left out of position_error).
    """
    if truth.shape != degraded.shape:
        raise LfidError(f"Clips of shape {truth.shape} and {degraded.shape} cannot be compared.")
    if steps < 2 or truth.shape[0] == 0:
        return {"pixel_mse": 0.0, "position_error": 0.0, "missing": 0.0, "samples": int(len(truth))}
    a, b = truth[:, 1:steps], degraded[:, 1:steps]
    mse = float(np.mean([np.mean((_rgb(x) - _rgb(y)) ** 2) for x, y in zip(a, b)]))
    size = truth.shape[-1]
    ys, xs = np.mgrid[0:size, 0:size]
    distances, present, missing = [], 0, 0
    for colour in MOVING_COLOURS:
        in_truth, in_degraded = a == colour, b == colour
        n_truth = in_truth.sum(axis=(-1, -2))
        n_degraded = in_degraded.sum(axis=(-1, -2))
        both = (n_truth > 0) & (n_degraded > 0)
        present += int((n_truth > 0).sum())
        missing += int(((n_truth > 0) & (n_degraded == 0)).sum())
        if not both.any():
            continue
        centre = []
        for mask, count in ((in_truth, n_truth), (in_degraded, n_degraded)):
            cy = (mask * ys).sum(axis=(-1, -2))[both] / count[both]
            cx = (mask * xs).sum(axis=(-1, -2))[both] / count[both]
            centre.append((cy, cx))
        distances.append(np.hypot(centre[0][0] - centre[1][0], centre[0][1] - centre[1][1]))
    position = float(np.concatenate(distances).mean() / size) if distances else 0.0
    return {"pixel_mse": mse, "position_error": position,
            "missing": missing / present if present else 0.0, "samples": int(len(truth))}
