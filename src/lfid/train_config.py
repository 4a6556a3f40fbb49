"""What a training run is: ``TrainConfig`` and the recipes (the paper's and
the CPU miniature's). A model family's own settings under a recipe live with
the family (``register_model(train_defaults=...)``); ``lfid.recipes`` merges them.

Apart from the training loop (``lfid.train``) so that the command line and
the experiment specs can read the configs without importing torch.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Optional

from lfid.errors import LfidError

INPUTS = ("image", "clip", "scene")
# The video classifiers (model families built for a clip length, num_frames):
# GD cells and AD's classifier; the runner and the CLI pass them the frames.
VIDEO_CLASSIFIERS = ("timesformer", "video-resnet")
AD_CLASSIFIER = "timesformer"  # AD's classifier where none is named: the paper's
PRECISIONS = ("auto", "bf16", "fp32")


@dataclass(frozen=True)
class TrainConfig:
    """A training run. Validated on creation.

    train_data: the dataset folder trained on (``lfid data build``).
    dev_data: a dataset folder whose loss and accuracy are logged each epoch.
    test_data: a dataset folder whose losses are measured at the end (paper Table 3).
    model, model_config: what ``build_model(model, **model_config)`` builds.
    input: "image" (first frame), "clip" (the first ``num_frames`` frames) or
        "scene" (the initial scene and the action as numbers: DQN).
    num_frames: frames per clip at 1 s intervals (1 for images).
    epochs: passes over the (balanced) training set.
    max_steps: stop after this many optimizer steps (the schedule still spans
        them); None = epochs x steps per epoch.
    batch_size: the global batch; each DDP process takes batch_size / world.
    lr: Adam's peak learning rate.
    lr_min: the learning rate the cosine decay ends at.
    warmup: the fraction of the steps over which the rate rises linearly
        from 0 to ``lr`` before the cosine decay (0 = none, the paper's).
    weight_decay: Adam's L2 weight decay.
    grad_clip: clip the gradient norm to this; None = no clipping.
    ema: score the run with an exponential moving average of its weights of
        this decay (timm's ModelEmaV3, its decay warmed up over the first
        steps), e.g. 0.999; None = the last weights.
    micro_batch: samples per forward/backward pass on each process; the
        gradients of batch_size / world / micro_batch passes are accumulated
        into one optimizer step. None = the whole per-process batch at once.
    grad_checkpointing: recompute activations in the backward pass (timm's
        and transformers' own switches) to fit large batches in memory.
    balanced: batches of half solved, half unsolved samples (the paper's);
        off: plain shuffled batches.
    balanced_draws: with ``balanced``, every batch exactly half solved and half
        unsolved, each half drawn with replacement (PHYRE's DQN); off: each
        epoch half and half, shuffled, so batches are balanced on average.
    augment: mirror scenes left-right at random (PHYRE's goals are symmetric).
    precision: auto (bf16 on GPUs that have it), bf16 or fp32.
    compile: torch.compile the model.
    channels_last: keep the model's convolution weights, and so its
        activations, in channels-last memory order, for which oneDNN has faster
        CPU kernels (docs/measurements.md); the same mathematics to float rounding.
    seed: seeds the weights, the batch order and the augmentation.
    init_seed: seeds the weights (and dropout) alone, apart from ``seed``;
        None = ``seed``. With ``data_seed`` it tells whether seeds diverge
        through the initial weights or through the order of the data.
    data_seed: seeds the batch order and the augmentation alone; None = ``seed``.
        Either one equal to ``seed`` is stored as None: it is the same run.
    log_every: write a metrics row every this many steps.
    checkpoint_every: save a checkpoint every this many steps (a run resumes from it).
    tensorboard: also log to TensorBoard (needs the tensorboard extra).
    """

    train_data: str
    dev_data: Optional[str] = None
    test_data: Optional[str] = None
    model: str = "vit"
    model_config: dict = field(default_factory=lambda: {"preset": "cpu"})
    input: str = "image"
    num_frames: int = 1
    epochs: int = 10
    max_steps: Optional[int] = None
    batch_size: int = 128
    lr: float = 1e-4
    lr_min: float = 1e-6
    warmup: float = 0.0
    weight_decay: float = 0.0
    grad_clip: Optional[float] = None
    ema: Optional[float] = None
    micro_batch: Optional[int] = None
    grad_checkpointing: bool = False
    balanced: bool = True
    balanced_draws: bool = False
    augment: bool = False
    precision: str = "auto"
    compile: bool = False
    channels_last: bool = False
    seed: int = 0
    init_seed: Optional[int] = None
    data_seed: Optional[int] = None
    log_every: int = 10
    checkpoint_every: int = 100
    tensorboard: bool = False

    def __post_init__(self):
        if self.input not in INPUTS:
            raise LfidError(f"input must be image, clip or scene, got {self.input!r}.")
        if self.precision not in PRECISIONS:
            raise LfidError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}.")
        for name in ("num_frames", "epochs", "batch_size", "log_every", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise LfidError(f"{name} must be a positive integer, got {value!r}.")
        if self.input in ("image", "scene") and self.num_frames != 1:
            raise LfidError(f"{self.input} input uses one frame; pass --input clip for several "
                            f"frames.")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise LfidError(f"max_steps must be a positive integer, got {self.max_steps!r}.")
        if not (isinstance(self.warmup, (int, float)) and 0 <= self.warmup < 1):
            raise LfidError(f"warmup is a fraction of the steps in [0, 1), got {self.warmup!r}.")
        if not (self.lr > 0 and 0 <= self.lr_min <= self.lr):
            raise LfidError(f"Need lr > 0 and 0 <= lr_min <= lr, got lr={self.lr}, "
                            f"lr_min={self.lr_min}.")
        if (self.model_config.get("freeze_predictor")
                and self.model_config.get("pretrained") in (None, "default")):
            raise LfidError("freeze_predictor needs a trained predictor: pass --pretrained "
                            "<predrnn run> (the serial schedule's first part).")
        if not isinstance(self.balanced_draws, bool) or (self.balanced_draws and not self.balanced):
            raise LfidError("balanced_draws draws each batch half solved, half unsolved; it needs "
                            "balanced batches (--balanced).")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise LfidError(f"grad_clip must be positive or None, got {self.grad_clip!r}.")
        if self.ema is not None and (isinstance(self.ema, bool) or not 0 < self.ema < 1):
            raise LfidError(f"ema is a decay in (0, 1), e.g. 0.999, or None, got {self.ema!r}.")
        for name in ("seed", "init_seed", "data_seed"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 0):
                raise LfidError(f"{name} must be a non-negative integer, got {value!r}.")
        if self.micro_batch is not None and (
                isinstance(self.micro_batch, bool) or not isinstance(self.micro_batch, int)
                or not 1 <= self.micro_batch <= self.batch_size):
            raise LfidError(f"micro_batch must be an integer from 1 to batch_size "
                            f"({self.batch_size}), got {self.micro_batch!r}.")

    @property
    def weights_seed(self) -> int:
        """The seed of the initial weights (``init_seed``, else ``seed``)."""
        return self.seed if self.init_seed is None else self.init_seed

    @property
    def order_seed(self) -> int:
        """The seed of the batch order and augmentation (``data_seed``, else ``seed``)."""
        return self.seed if self.data_seed is None else self.data_seed

    def identity(self) -> dict:
        """The config as plain JSON data, as a run folder's config.json holds it
        and its run id digests it. Fields added after runs were stored
        (``LATER_FIELDS``) are left out while at their default, so those runs
        keep their ids and are reused. An ``init_seed`` or ``data_seed`` equal
        to ``seed`` trains the same run as none, so it is left out too; it is
        kept on the config itself, so a ``replace(config, seed=other)`` still
        pins it."""
        data = json.loads(json.dumps(asdict(self)))
        for name in ("init_seed", "data_seed"):
            if data[name] == self.seed:
                data[name] = None
        for name, default in LATER_FIELDS.items():
            if data.get(name) == default:
                del data[name]
        return data


# TrainConfig fields added after runs were stored, with their defaults.
LATER_FIELDS = {"ema": None, "init_seed": None, "data_seed": None, "balanced_draws": False,
                "channels_last": False}

# The paper's recipe (Adam 1e-4 -> 1e-6, 10 epochs, batch 128, balanced
# batches, no gradient clipping) and the CPU miniature's for tiny models,
# tuned on fold 0's train split against its dev split (docs/cpu-miniature.md).
# It mirrors scenes (physics and PHYRE's goals are left-right symmetric), warms
# up over 10 % of the steps (without it the tiny ViT sat on the ln 2 plateau
# and collapsed on harder data), and trains a fixed number of steps, since its
# datasets (cpu-lfi: ~200k first frames) are far larger than 2 cores can pass
# over 10 times.
TRAIN_PRESETS = {
    "paper": dict(epochs=10, batch_size=128, lr=1e-4, lr_min=1e-6, grad_clip=None),
    "cpu": dict(epochs=10, max_steps=3000, batch_size=32, lr=3e-4, lr_min=1e-5, warmup=0.1,
                augment=True, grad_clip=1.0),
}
# The model sizes every family builds (its ``preset`` config): the paper's
# base models at 224 px, or the CPU miniature's tiny ones at 64 px.
MODEL_SIZES = ("paper", "cpu")
