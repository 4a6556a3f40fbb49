"""A trained run, loaded: from its run folder, a checkpoint file, an
exported folder (``lfid export``) or ``hf:OWNER/NAME`` in the local Hugging
Face cache. Each holds the construction config and the training config, and
both are checked (``lfid.models.rebuild``, ``lfid.validate``) before a model
is built; training (``lfid.train``), scoring and export all load through here.
"""

from __future__ import annotations

from pathlib import Path

from lfid.checkpoints import checkpoint_path, load_checkpoint, scored_weights
from lfid.errors import LfidError
from lfid.hub import CONFIG, TRAINING, export_json, export_weights, is_export, resolve_run
from lfid.models.registry import rebuild
from lfid.train_config import TrainConfig
from lfid.validate import dataclass_from_json


def load_model(path: Path, device: str = "cpu") -> tuple:
    """(model in eval mode, TrainConfig) from a run folder, a checkpoint file,
    an exported folder (``lfid export``) or ``hf:OWNER/NAME`` in the local
    Hugging Face cache, with no command line: each holds the construction config."""
    path = resolve_run(path)
    if is_export(path):
        model, config = load_export(path)
        return model.to(device), config
    path = checkpoint_path(Path(path))
    if not path.is_file():
        raise LfidError(f"No checkpoint at {path}; train first with `lfid train`.")
    state = load_checkpoint(path)
    if not isinstance(state, dict) or "model" not in state:
        raise LfidError(f"{path} is not an lfid checkpoint; pass a run folder of `lfid train`.")
    config = dataclass_from_json(TrainConfig, state.get("train_config"),
                                 f"the training config of {path}")
    model = rebuild(state.get("model_config"), f"the model config of {path}")
    check_run_matches(model, config, str(path))
    try:
        model.load_state_dict(scored_weights(state))
    except (RuntimeError, KeyError, TypeError) as error:
        first = (str(error).strip().splitlines() or [""])[0][:160]
        raise LfidError(f"The weights in {path} do not fit the model its config describes "
                        f"({first}).") from None
    return model.to(device).eval(), config


def load_export(folder: Path) -> tuple:
    """(model in eval mode on the CPU, TrainConfig) of an exported folder.
    Every file is checked against its hash, the model config against its
    family's schema, and the training config against TrainConfig's fields
    before anything is built; a folder that fails is refused in one sentence."""
    folder = Path(folder)
    config, tensors = export_weights(folder)  # every file checked against its hash, once
    train = dataclass_from_json(TrainConfig, export_json(folder, TRAINING), f"{folder / TRAINING}")
    model = rebuild(config, f"{folder / CONFIG}")
    check_run_matches(model, train, str(folder))
    try:
        model.load_state_dict(tensors)
    except (RuntimeError, KeyError, TypeError) as error:
        first = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
        raise LfidError(f"The weights in {folder} do not fit the model its {CONFIG} describes "
                        f"({first}).") from None
    return model.eval(), train


def check_run_matches(model, train, where: str) -> None:
    """The training config describes this model: its family, input and frames."""
    name = model.lfid_config["name"]
    kind = getattr(model, "input_kind", None)
    if train.model != name:
        raise LfidError(f"{where}: the training config names the model {train.model!r:.40} but "
                        f"the model config {name!r}; export the run again.")
    if kind is not None and kind != train.input:
        raise LfidError(f"{where}: the {name} model takes {kind} input but the training config "
                        f"says {train.input!r:.20}; export the run again.")
    frames = model.lfid_config.get("num_frames")
    if frames is not None and frames != train.num_frames:
        raise LfidError(f"{where}: the model config has {frames} frames but the training config "
                        f"{train.num_frames}; export the run again.")
