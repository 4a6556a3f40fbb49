"""Torch datasets over built sample datasets (``lfid data build``).

The dataset reads the sample store (``lfid.data.build``); it never calls the
simulator (the peers' loaders re-simulated every sample in ``__getitem__``,
every epoch). A batch's samples are read with one ``pread`` each from their
task's frames file and decoded exactly (``lfid.data.codec``); colour indices
become RGB floats in [0, 1] by one vectorised palette lookup per batch
(``__getitems__``, which torch's DataLoader uses when present), or on the
training device (``lfid.data.loader``).

Modes:
    image: x float32 (3, R, R), the first frame with the red ball (LfI).
    clip:  x float32 (T, 3, R, R), the first T frames at 1 s intervals (LfD).
    scene: x a ``SceneActions``: the task's initial scene without the ball,
           uint8 colour indices (R, R), and the action, float32 (3,) (PHYRE's
           DQN; a dataset built with ``frames=0``).
Labels are float32 scalars, 1.0 = solved.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

import os
import zlib

from lfid.data import codec
from lfid.data.layout import FORMAT, TASK_FILES, task_folder
from lfid.sim.frames import PALETTE_FLOAT
from lfid.errors import LfidError
from lfid.files import read_json, sha256_file

MODES = ("image", "clip", "scene")


@dataclass(frozen=True)
class SceneActions:
    """A batch of (scene, action) inputs, as one tensor is elsewhere: it
    moves to a device and slices into micro-batches.

    scenes: uint8 (B, R, R) colour indices, row 0 at the bottom of the scene.
    actions: float32 (B, 3) in [0, 1] (x, y, radius).
    """

    scenes: torch.Tensor
    actions: torch.Tensor

    def to(self, device, non_blocking: bool = False) -> "SceneActions":
        return SceneActions(self.scenes.to(device, non_blocking=non_blocking),
                            self.actions.to(device, non_blocking=non_blocking))

    def __getitem__(self, rows) -> "SceneActions":
        return SceneActions(self.scenes[rows], self.actions[rows])

    def __len__(self) -> int:
        return len(self.actions)


def mirror_actions(actions: np.ndarray) -> np.ndarray:
    """Actions (..., 3 or 6) of the left-right mirrored scene: x -> 1 - x for
    each ball (its centre is at x * 255 px and column c mirrors to 255 - c)."""
    mirrored = np.array(actions, np.float32, copy=True)
    for x in range(0, mirrored.shape[-1], 3):  # (x, y, radius) per ball
        mirrored[..., x] = 1.0 - mirrored[..., x]
    return mirrored


def frames_to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 colour indices (B, T, R, R) -> float32 RGB in [0, 1] (B, T, 3, R, R).

    One lookup per channel straight into channel-first memory: 3x faster than
    gathering (B, T, R, R, 3) and permuting. Training and scoring both use it,
    so a model sees the same input in both.
    """
    frames = np.asarray(frames)
    x = np.empty(frames.shape[:2] + (3,) + frames.shape[2:], np.float32)
    for channel in range(3):
        np.take(PALETTE_FLOAT[:, channel], frames, out=x[:, :, channel])
    return torch.from_numpy(x)


def load_manifest(root: Path) -> dict:
    manifest = read_json(Path(root) / "manifest.json")
    if manifest is None:
        raise LfidError(f"{root} holds no complete dataset (no manifest.json); build it with "
                        f"`lfid data build`, or finish an interrupted build by running it again.")
    if manifest.get("format") != FORMAT:
        raise LfidError(f"{root} was built by an older lfid (dataset format "
                        f"{manifest.get('format')}, this one reads {FORMAT}); delete it and "
                        f"build it again.")
    return manifest


def _open_task(folder: Path, meta_sha256: str, resolution: int, verify: bool) -> dict:
    """A task's small arrays (its frames stay on disk) and meta."""
    meta_path = folder / "meta.json"
    meta = read_json(meta_path)
    if meta is None:
        raise LfidError(f"{meta_path} is missing or unreadable; delete {folder} and run "
                        f"`lfid data build` again.")
    if verify and sha256_file(meta_path) != meta_sha256:
        raise LfidError(f"{folder} was rebuilt after this dataset's manifest was written; build "
                        f"the dataset again so that its manifest lists it.")
    arrays = {}
    for name in TASK_FILES:
        path = folder / name
        if verify and (not path.exists() or sha256_file(path) != meta["sha256"][name]):
            raise LfidError(f"{path} is missing or corrupt (its sha256 differs from meta.json); "
                            f"delete {folder} and run `lfid data build` again.")
        if name == "frames.bin":
            continue
        if name == "reference.bin":
            try:
                arrays["reference"] = codec.decode_reference(path.read_bytes(), resolution)
            except (OSError, ValueError, zlib.error) as error:
                raise LfidError(f"{path} is unreadable ({error}); delete {folder} and run "
                                f"`lfid data build` again.") from None
            continue
        try:
            arrays[name[:-4]] = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise LfidError(f"{path} is unreadable ({error}); delete {folder} and run "
                            f"`lfid data build` again.") from None
    offsets = arrays["offsets"]
    size = (folder / "frames.bin").stat().st_size if (folder / "frames.bin").exists() else -1
    if len(offsets) != meta["samples"] + 1 or int(offsets[-1]) != size or any(
            len(arrays[k]) != meta["samples"] for k in ("labels", "actions", "action_index")):
        raise LfidError(f"{folder} does not hold the {meta['samples']} samples its meta.json "
                        f"lists; delete it and run `lfid data build` again.")
    return arrays


class PhyreSamples(Dataset):
    """Samples of a built dataset as tensors.

    Args:
        root: the dataset folder.
        mode: "image", "clip" or "scene" (a dataset built with ``frames=0``).
        num_frames: T for clip mode (1, 2, 4, 8, ... up to the frames stored).
        augment: mirror scenes left-right with probability 1/2 (gravity is
            vertical, so a mirrored scene obeys the same physics and keeps its
            outcome); seeded per (seed, epoch, index), so runs repeat.
        verify: check the sha256 of every task's files on opening.
    """

    def __init__(self, root: Path, mode: str = "image", num_frames: int = 1,
                 augment: bool = False, seed: int = 0, verify: bool = True):
        if mode not in MODES:
            raise LfidError(f"Unknown dataset mode {mode!r}; choose image, clip or scene.")
        self.root = Path(root)
        self.manifest = load_manifest(self.root)
        stored = self.manifest["config"]["frames"]
        if (mode == "scene") != (stored == 0):
            raise LfidError(
                f"{self.root} holds scenes and actions (frames 0), which only scene input reads; "
                f"pass --input scene or build it with frames >= 1." if stored == 0 else
                f"{self.root} holds frames, but scene input reads scenes and actions; build a "
                f"dataset with --frames 0 for it.")
        if mode == "clip" and not 1 <= num_frames <= stored:
            raise LfidError(f"num_frames must be from 1 to {stored} (frames stored in "
                            f"{self.root}), got {num_frames}.")
        self.mode, self.num_frames = mode, (num_frames if mode == "clip" else 1)
        self.augment, self.seed, self.epoch = augment, seed, 0
        store = self.root / self.manifest["samples_dir"]
        self.resolution = self.manifest["config"]["resolution"]
        tasks = [_open_task(task_folder(store, t), self.manifest["task_meta_sha256"][t],
                            self.resolution, verify) for t in self.manifest["tasks"]]
        self._frame_files = [str(task_folder(store, t) / "frames.bin")
                             for t in self.manifest["tasks"]]
        self._references = [t["reference"] for t in tasks]
        self._sample_offsets = [t["offsets"] for t in tasks]
        sizes = np.array([len(t["labels"]) for t in tasks], np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(sizes)])
        self.labels = np.concatenate([t["labels"] for t in tasks]).astype(np.float32) \
            if tasks else np.zeros(0, np.float32)
        self.actions = np.concatenate([t["actions"] for t in tasks]) if tasks \
            else np.zeros((0, 3), np.float32)
        self.task_index = np.repeat(np.arange(len(tasks), dtype=np.int32), sizes)
        self.action_index = np.concatenate([t["action_index"] for t in tasks]) if tasks \
            else np.zeros(0, np.int32)

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def set_epoch(self, epoch: int) -> None:
        """Changes the augmentation draw (call once per epoch)."""
        self.epoch = int(epoch)

    def task_id(self, index: int) -> str:
        return self.manifest["tasks"][int(self.task_index[index])]

    def frames_shape(self, count: int) -> tuple:
        """(count, T, R, R): the shape of ``count`` samples' colour frames."""
        return (count, self.num_frames, self.resolution, self.resolution)

    def colour_frames(self, indices: Sequence[int], out: Optional[np.ndarray] = None) -> np.ndarray:
        """uint8 (B, T, R, R) colour indices of the samples (T = num_frames),
        decoded into ``out`` where given (uint8, ``frames_shape(B)``)."""
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= len(self)):
            raise IndexError(f"sample index out of range [0, {len(self)})")
        task_of = np.searchsorted(self._offsets, indices, side="right") - 1
        if out is None:
            out = np.empty(self.frames_shape(len(indices)), np.uint8)
        elif out.shape != self.frames_shape(len(indices)) or out.dtype != np.uint8:
            raise ValueError(f"out must be uint8 {self.frames_shape(len(indices))}, "
                             f"got {out.dtype} {out.shape}")
        if self.mode == "scene":  # one scene per task: its reference frame
            for task in np.unique(task_of):
                out[task_of == task, 0] = self._references[task]
            return out
        for task in np.unique(task_of):
            rows = np.flatnonzero(task_of == task)
            local = indices[rows] - self._offsets[task]
            starts = self._sample_offsets[task]
            reference = self._references[task]
            # One open per task and batch; no file stays open, so a dataset
            # of 2,500 tasks needs no descriptors and pickles to workers.
            fd = os.open(self._frame_files[task], os.O_RDONLY)
            try:
                for row, j in zip(rows, local):
                    blob = os.pread(fd, int(starts[j + 1] - starts[j]), int(starts[j]))
                    codec.decode_into(blob, reference, out[row])
            finally:
                os.close(fd)
        return out

    def index_batch(self, indices: Sequence[int], out: Optional[np.ndarray] = None) -> tuple:
        """(uint8 colour indices (B, T, R, R), mirrored where augmentation
        draws it; float32 labels (B,)): what the loader ships to the device.
        ``out``: as in ``colour_frames``."""
        frames = self.colour_frames(indices, out)
        if self.augment:
            flips = self._flips(indices).numpy()
            frames[flips] = frames[flips][..., ::-1]
        return frames, self.labels[np.asarray(indices, dtype=np.int64)]

    def batch_actions(self, indices: Sequence[int]) -> np.ndarray:
        """float32 (B, 3): the samples' actions, mirrored (x -> 1 - x) where
        ``index_batch`` mirrors their scenes."""
        actions = self.actions[np.asarray(indices, dtype=np.int64)]
        if self.augment:
            flips = self._flips(indices).numpy()
            actions[flips] = mirror_actions(actions[flips])
        return actions

    def __getitems__(self, indices: Sequence[int]) -> tuple:
        frames, labels = self.index_batch(indices)
        if self.mode == "scene":
            x = SceneActions(torch.from_numpy(frames[:, 0]),
                             torch.from_numpy(self.batch_actions(indices)))
            return x, torch.from_numpy(labels)
        x = frames_to_tensor(frames)                         # (B, T, 3, R, R)
        if self.mode == "image":
            x = x[:, 0]
        return x, torch.from_numpy(labels)

    def __getitem__(self, index: int) -> tuple:
        x, y = self.__getitems__([index])
        return x[0], y[0]

    def _flips(self, indices: Sequence[int]) -> torch.Tensor:
        draws = [np.random.default_rng([self.seed, self.epoch, int(i)]).random() < 0.5
                 for i in indices]
        return torch.tensor(draws, dtype=torch.bool)


def collate_batch(batch):
    """Collate for DataLoader: ``__getitems__`` already returns (x, y) batches."""
    return batch


class BalancedSampler(Sampler):
    """Epochs of ``len(labels)`` indices, half solved and half unsolved:
    positives are drawn with replacement where they are scarce, negatives
    without replacement where there are enough, then shuffled. Seeded by
    (seed, epoch); ``rank``/``world_size`` give each DDP process a disjoint slice.

    draws_per_batch: PHYRE's DQN sampling instead (neural_agent.train with
    --dqn-balance-classes=1): every batch of this size is exactly half solved
    and half unsolved, each half drawn with replacement.
    """

    def __init__(self, labels: np.ndarray, seed: int = 0, rank: int = 0, world_size: int = 1,
                 num_samples: Optional[int] = None, draws_per_batch: Optional[int] = None):
        labels = np.asarray(labels)
        self.positives = np.flatnonzero(labels > 0.5)
        self.negatives = np.flatnonzero(labels <= 0.5)
        if len(self.positives) == 0 or len(self.negatives) == 0:
            raise LfidError("A balanced sampler needs both solved and unsolved samples; this "
                            "dataset has only one class (build it with more tasks or actions).")
        self.seed, self.rank, self.world_size, self.epoch = seed, rank, world_size, 0
        self.num_samples = int(num_samples or len(labels))
        self.draws_per_batch = draws_per_batch

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def epoch_indices(self) -> np.ndarray:
        rng = np.random.default_rng([self.seed, self.epoch])
        if self.draws_per_batch:
            size = self.draws_per_batch
            half = size // 2
            return np.concatenate([
                np.concatenate([rng.choice(self.positives, size=half),
                                rng.choice(self.negatives, size=size - half)])
                for _ in range(self.num_samples // size)] or [np.zeros(0, np.int64)])
        half = self.num_samples // 2
        parts = []
        for pool, count in ((self.positives, half), (self.negatives, self.num_samples - half)):
            parts.append(rng.choice(pool, size=count, replace=count > len(pool)))
        indices = np.concatenate(parts)
        rng.shuffle(indices)
        return indices

    def __iter__(self) -> Iterator[int]:
        indices = self.epoch_indices()
        per_rank = len(indices) // self.world_size
        mine = indices[self.rank * per_rank:(self.rank + 1) * per_rank]
        return iter(mine.tolist())

    def __len__(self) -> int:
        return self.num_samples // self.world_size
