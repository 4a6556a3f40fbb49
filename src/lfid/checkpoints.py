"""Reading and writing training checkpoints, safely.

A checkpoint holds only tensors and plain data (numbers, strings, lists,
dicts): the model and optimizer state, the step, RNG states (numpy's as a
tensor, not a pickled array) and the configs. It is read with
``torch.load(weights_only=True)``, so a checkpoint that someone shares cannot
run code when it is loaded: one that carries any other object is refused.

This module sits below both the models (serial AD reads a predictor run) and
the training loop, so neither imports the other.
"""

from __future__ import annotations

import os
import pickle
import random
from pathlib import Path

import numpy as np
import torch

from lfid.errors import LfidError

CHECKPOINT = "last.pt"


def checkpoint_path(run: Path) -> Path:
    """The checkpoint file of a run folder (a file path is returned as is)."""
    run = Path(run)
    return run / "checkpoints" / CHECKPOINT if run.is_dir() else run


def rng_states() -> dict:
    """Every RNG the loop draws from, as tensors and plain numbers."""
    kind, keys, position, has_gauss, cached = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)),
                      "position": int(position), "has_gauss": int(has_gauss),
                      "cached": float(cached)},
            "python": random.getstate(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None}


def restore_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["position"],
                         n["has_gauss"], n["cached"]))
    python = states["python"]
    random.setstate((python[0], tuple(python[1]), python[2]))
    if states["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def scored_weights(state: dict) -> dict:
    """The weights a trained run is scored, exported and reused with: the
    moving average where the run kept one (``TrainConfig.ema``), else the
    trained weights."""
    return state.get("ema", state["model"])


def save_checkpoint(path: Path, state: dict) -> None:
    """Write ``state`` atomically (a reader never sees half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """A checkpoint's state; refuses one that holds anything but tensors and plain data."""
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as error:
        first = str(error).strip().splitlines()[0][:160] if str(error).strip() else "unknown type"
        raise LfidError(f"Checkpoint {path} holds objects other than tensors and plain data, so "
                        f"it was not loaded (loading it could run code: {first}); use a "
                        f"checkpoint written by lfid.") from None
    except (OSError, RuntimeError, EOFError, ValueError) as error:  # truncated, garbled, not ours
        first = (str(error).strip().splitlines() or [type(error).__name__])[0][:160]
        raise LfidError(f"Checkpoint {path} is unreadable ({first}); use a checkpoint written "
                        f"by lfid.") from None
