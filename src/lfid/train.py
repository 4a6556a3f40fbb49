"""One training loop for every model.

BCE with logits, Adam, and a cosine schedule from ``lr`` to ``lr_min`` over
the whole run, stepped once per optimizer step (the authors' code stepped a
10-step cosine per batch, so its learning rate oscillated). Optional bf16
autocast, torch.compile, gradient clipping (off in the paper's recipe, which
has none), gradient checkpointing and micro-batches with gradient
accumulation (the same mathematics as one batch: an 8-frame TimeSformer-base
batch of 128 does not fit an 80 GB GPU in one piece), and a guard that stops
on a non-finite loss. Launched by ``torchrun``, it runs DDP (NCCL on GPUs,
gloo on CPU) with each process drawing its own slice of the seeded sampler;
the ranks agree at every step on whether to stop (a signal or a non-finite
loss seen by any one of them), so none is left waiting in an all-reduce.

A run is a folder::

    config.json         the resolved TrainConfig
    metrics.jsonl       one JSON line per log step (loss, lr, samples/s) and per dev evaluation
    checkpoints/last.pt written atomically: model, optimizer, scheduler, step,
                        RNG states, the model's construction config, the TrainConfig
                        (tensors and plain data only: lfid.checkpoints)
    summary.json        written when the run ends

``resume="auto"`` continues from ``checkpoints/last.pt``: batches are a pure
function of (seed, epoch, step), so an interrupted and resumed run ends with
the same weights as an uninterrupted one. Ctrl-C (SIGINT) or SIGTERM saves a
checkpoint at the next step boundary and stops.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.checkpoints import (CHECKPOINT, load_checkpoint, restore_rng_states, rng_states,
                              save_checkpoint)
from lfid.data.dataset import BalancedSampler, PhyreSamples
from lfid.data.loader import device_batches
from lfid.errors import LfidError
from lfid.files import read_json, write_json_atomic
from lfid.locks import claim
from lfid.progress import progress_bar
from lfid.stopping import StopRequest
from lfid.models import build_model
from lfid.version import code_version
# The run's configuration and the recipes live apart from the loop (no torch there):
from lfid.recipes import preset_config  # noqa: F401  (lfid.train.preset_config, as before)
from lfid.train_config import (INPUTS, PRECISIONS, TRAIN_PRESETS,  # noqa: F401
                               TrainConfig)

def cosine_lr(step: int, total_steps: int, lr: float, lr_min: float, warmup: float = 0.0) -> float:
    """The learning rate after ``step`` optimizer steps of ``total_steps``:
    lr at step 0 (or after the first ``warmup`` fraction of the steps, over
    which it rises linearly from lr / warmup steps), lr_min at the end,
    half-way between them in the middle of the decay."""
    warm = int(warmup * total_steps)
    if step < warm:
        return lr * (step + 1) / warm
    progress = min(step - warm, total_steps - warm) / max(total_steps - warm, 1)
    return lr_min + 0.5 * (lr - lr_min) * (1.0 + math.cos(math.pi * progress))


@dataclass
class _Distributed:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False  # this run made the process group, so it ends it

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: torch.device) -> _Distributed:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return _Distributed()
    import torch.distributed as dist

    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return _Distributed(dist.get_rank(), dist.get_world_size(),
                        int(os.environ.get("LOCAL_RANK", "0")), owns)


def pick_device() -> torch.device:
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device("cpu")


def autocast_for(precision: str, device: torch.device):
    """bf16 autocast where asked, or by default on GPUs that support it."""
    use_bf16 = precision == "bf16" or (
        precision == "auto" and device.type == "cuda" and torch.cuda.is_bf16_supported())
    return torch.autocast(device.type, dtype=torch.bfloat16) if use_bf16 else nullcontext()


class _ShuffleSampler:
    """A seeded permutation per epoch (when batches need not be balanced);
    ``_epoch_batches`` slices it per DDP rank."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = n, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def epoch_indices(self) -> np.ndarray:
        return np.random.default_rng([self.seed, self.epoch]).permutation(self.n)


def epoch_batches(indices: np.ndarray, batch_size: int, rank: int = 0, world_size: int = 1) -> list:
    """This rank's share of each global batch of an epoch's sample order.

    Global batch s is indices[s * B : (s + 1) * B] whatever the world size;
    rank r takes its r-th slice of B / W samples. So ranks see disjoint data,
    and W ranks (DDP averaging their gradients) take the same optimizer steps
    as one process with the same global batch. A last partial batch is dropped.
    """
    per_rank = batch_size // world_size
    batches = []
    for start in range(0, len(indices) - batch_size + 1, batch_size):
        offset = start + rank * per_rank
        batches.append(indices[offset:offset + per_rank])
    return batches


def _epoch_batches(sampler, epoch: int, batch_size: int, dist_info: _Distributed) -> list:
    sampler.set_epoch(epoch)
    return epoch_batches(sampler.epoch_indices(), batch_size, dist_info.rank, dist_info.world_size)


def _save_checkpoint(path: Path, model: nn.Module, optimizer, scheduler, step: int,
                     config: TrainConfig, averaged: Optional[nn.Module],
                     seconds: float) -> None:
    """"model" holds the trained weights (a resumed run continues from them),
    "ema" their moving average where the run keeps one (what it is scored
    with: ``scored_weights``); "seconds" the training time it took to reach
    "step", summed over every call that trained it."""
    state = {
        "model": model.state_dict(), "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(), "step": step, "rng": rng_states(),
        "seconds": seconds,
        "model_config": model.lfid_config, "train_config": asdict(config),
        "code_version": code_version()}
    if averaged is not None:
        state["ema"] = averaged.module.state_dict()
    save_checkpoint(path, state)


class TrainingObjective(nn.Module):
    """What one training step optimises, as a module so DDP wraps it.

    A model with ``objective(x, y, progress)`` (PredRNN, the AD pipeline)
    defines its own losses (progress = steps done / total steps, for reverse
    scheduled sampling); any other model gets BCE with logits on ``model(x)``.
    Returns a dict: "loss" (optimised), "logits" (or None) and float
    components that the run logs ("bce", "dynamics", ...).
    """

    def __init__(self, model: nn.Module, precision: str, device: torch.device):
        super().__init__()
        self.model, self.precision, self.device = model, precision, device

    def forward(self, x: torch.Tensor, y: torch.Tensor, progress: float = 1.0) -> dict:
        with autocast_for(self.precision, self.device):
            if hasattr(self.model, "objective"):
                out = self.model.objective(x, y, progress)
            else:
                out = {"logits": self.model(x)}
        if out.get("logits") is not None:
            out["logits"] = out["logits"].float()
            if "bce" not in out:
                out["bce"] = F.binary_cross_entropy_with_logits(out["logits"], y)
            out.setdefault("loss", out["bce"])
        out["loss"] = out["loss"].float()
        return out


def accumulate_gradients(forward_model: nn.Module, x: torch.Tensor, y: torch.Tensor,
                         progress: float, micro_batch: Optional[int]) -> dict:
    """Forward and backward one batch (B, ...) in micro-batches of at most
    ``micro_batch`` samples, accumulating into ``.grad``.

    Each micro-batch's loss is weighted by its share of the batch, so the
    accumulated gradient is that of the batch's mean loss, as in one pass.
    Under DDP the gradients are all-reduced once, on the last micro-batch.
    Returns the batch's loss (a float tensor) and its logged components,
    weighted alike; the caller zeroes gradients before and steps after.
    """
    size = len(y)
    step = micro_batch or size
    starts = list(range(0, size, step))
    totals: dict = {}
    for number, start in enumerate(starts):
        xm, ym = x[start:start + step], y[start:start + step]
        last = number == len(starts) - 1
        sync = nullcontext() if last or not hasattr(forward_model, "no_sync") \
            else forward_model.no_sync()
        with sync:
            out = forward_model(xm, ym, progress)
            share = len(ym) / size
            (out["loss"] * share).backward()
        for key in ("loss", "bce", "dynamics"):
            if out.get(key) is not None:
                totals[key] = totals.get(key, 0.0) + out[key].detach().float() * share
    return totals


def agree(dist_info: "_Distributed", device: torch.device, *flags: bool) -> tuple:
    """Each flag OR-ed over every DDP rank (one tiny all-reduce); as is on one process."""
    if dist_info.world_size == 1:
        return tuple(bool(f) for f in flags)
    tensor = torch.tensor([float(f) for f in flags], device=device)
    torch.distributed.all_reduce(tensor, op=torch.distributed.ReduceOp.MAX)
    return tuple(bool(v) for v in tensor.tolist())


@torch.no_grad()
def evaluate_split(objective: TrainingObjective, data: PhyreSamples, dist_info: _Distributed,
                   batch: int = 256) -> dict:
    """Mean of every loss component (and accuracy at threshold 0.5, where the
    model gives logits) over a dataset, summed over DDP ranks."""
    objective.eval()
    indices = np.arange(len(data))[dist_info.rank::dist_info.world_size]
    sums: dict = {}
    count = 0
    for start in range(0, len(indices), batch):
        x, y = data.__getitems__(indices[start:start + batch])
        x, y = x.to(objective.device), y.to(objective.device)
        out = objective(x, y)
        values = {k: v.item() for k, v in out.items() if k != "logits" and v is not None}
        if out.get("logits") is not None:
            values["accuracy"] = ((out["logits"] > 0).float() == y).float().mean().item()
        for key, value in values.items():
            sums[key] = sums.get(key, 0.0) + value * len(y)
        count += len(y)
    keys = sorted(sums)
    totals = torch.tensor([sums[k] for k in keys] + [count], dtype=torch.float64,
                          device=objective.device)
    if dist_info.world_size > 1:
        torch.distributed.all_reduce(totals)
    objective.train()
    *values, total = totals.tolist()
    return {**{k: v / max(total, 1) for k, v in zip(keys, values)}, "samples": int(total)}


def finished_summary(out_dir: Path, config: TrainConfig) -> Optional[dict]:
    """The summary of this very run, trained to its end, in ``out_dir``
    (None where it is missing, interrupted, or of another config)."""
    summary = read_json(Path(out_dir) / "summary.json")
    stored = read_json(Path(out_dir) / "config.json")
    if summary is None or summary["interrupted"] or \
            stored != config.identity():
        return None
    return summary


def _drop_rows_after(path: Path, step: int) -> None:
    """Keep the metric rows up to the checkpoint a run resumes from: a run
    killed after its last checkpoint logged steps it now trains again, and
    each step stays logged once."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            break  # a cut last line
        if row.get("step", 0) > step:
            break
        kept.append(line)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(f"{line}\n" for line in kept))
    os.replace(tmp, path)


def train(config: TrainConfig, out_dir: Path, resume: str = "auto", progress: bool = True,
          stop_after_steps: Optional[int] = None, loader_workers: int = 0,
          log: Callable[[str], None] = print) -> dict:
    """Train; returns the summary (also written to summary.json).

    One process (no torchrun) claims the run folder first (``lfid.locks``):
    a second driver training the same run waits, saying so through ``log``,
    and then returns the finished run's summary; one whose holder died
    resumes from its checkpoint. Under torchrun the launcher holds the claim
    (``lfid.train_job``).

    resume: "auto" (continue from the run's checkpoint if there is one) or
        "never" (refuse a folder that already holds a checkpoint).
    stop_after_steps: behave as if interrupted after this many steps (what a
        SIGINT does at a step boundary); for tests of resuming.
    loader_workers: DataLoader worker processes that read and mirror the
        batches (0: one background thread). Not part of the run's identity:
        the batches are the same however many there are.
    """
    out_dir = Path(out_dir)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        return _train(config, out_dir, resume, progress, stop_after_steps, loader_workers)
    with claim(out_dir, f"the training of {out_dir.name}",
               lambda: finished_summary(out_dir, config) is not None, log) as mine:
        if not mine and resume != "never":  # "never" refuses the finished run below
            return finished_summary(out_dir, config)
        return _train(config, out_dir, resume, progress, stop_after_steps, loader_workers)


def _train(config: TrainConfig, out_dir: Path, resume: str, progress: bool,
           stop_after_steps: Optional[int], loader_workers: int) -> dict:
    device = pick_device()
    dist_info = _init_distributed(device)
    last = out_dir / "checkpoints" / CHECKPOINT
    stored = read_json(out_dir / "config.json")
    wanted = config.identity()
    if stored is not None and stored != wanted:
        changed = sorted(k for k in wanted if stored.get(k) != wanted.get(k))
        raise LfidError(f"{out_dir} holds a run with another config (differs in "
                        f"{', '.join(changed)}); choose another --out.")
    if last.exists() and resume == "never":
        raise LfidError(f"{out_dir} already holds a checkpoint; pass --resume auto to continue it "
                        f"or choose another --out.")

    # The weights (and dropout) draw from torch's generator, the batch order
    # and the mirroring from their own seeded generators: init_seed and
    # data_seed can vary one while the other stays fixed.
    torch.manual_seed(config.weights_seed)
    np.random.seed(config.order_seed)
    random.seed(config.order_seed)
    frames = config.num_frames if config.input == "clip" else 1
    train_data = PhyreSamples(config.train_data, mode=config.input, num_frames=frames,
                              augment=config.augment, seed=config.order_seed)
    dev_data, test_data = (PhyreSamples(path, mode=config.input, num_frames=frames)
                           if path else None for path in (config.dev_data, config.test_data))
    sampler = (BalancedSampler(train_data.labels, seed=config.order_seed,
                               draws_per_batch=config.batch_size if config.balanced_draws else None)
               if config.balanced else _ShuffleSampler(len(train_data), config.order_seed))
    if config.batch_size % dist_info.world_size:
        raise LfidError(f"The batch of {config.batch_size} does not split evenly over "
                        f"{dist_info.world_size} processes; pass a --batch-size that is a "
                        f"multiple of {dist_info.world_size}.")
    steps_per_epoch = len(sampler.epoch_indices()) // config.batch_size
    if steps_per_epoch == 0:
        raise LfidError(f"The training set ({len(train_data)} samples) is smaller than one batch "
                        f"of {config.batch_size}; lower --batch-size.")
    total_steps = config.max_steps or config.epochs * steps_per_epoch

    model_config = dict(config.model_config)
    if config.input == "scene":  # the action's numbers come from the data: 3 per red ball
        model_config.setdefault("action_dims", int(train_data.actions.shape[1]))
    model = build_model(config.model, **model_config).to(device)
    if config.channels_last:  # 4-d weights only; the optimizer's state follows the parameters
        model = model.to(memory_format=torch.channels_last)
    if getattr(model, "input_kind", config.input) != config.input:
        raise LfidError(f"{config.model} takes {model.input_kind} input but the run asks for "
                        f"{config.input}; pass --input {model.input_kind}.")
    if getattr(model, "image_size", train_data.resolution) != train_data.resolution:
        raise LfidError(f"The model expects {model.image_size} px input but {config.train_data} "
                        f"holds {train_data.resolution} px frames; build the data at that "
                        f"resolution or pass image_size.")
    trainable = [p for p in model.parameters() if p.requires_grad]  # a frozen predictor is not
    optimizer = torch.optim.Adam(trainable, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: cosine_lr(s, total_steps, config.lr, config.lr_min,
                                       config.warmup) / config.lr)
    # The weights the run is scored with: a moving average of the trained
    # ones where config.ema asks (timm's, so its warm-up of the decay is
    # the maintained one), which damps the last steps' noise.
    averaged = None
    if config.ema is not None:
        from timm.utils import ModelEmaV3  # timm loads slowly; only runs that average need it

        averaged = ModelEmaV3(model, decay=config.ema, use_warmup=True)
    step, seconds_before = 0, 0.0
    if last.exists():
        state = load_checkpoint(last, map_location=device)
        model.load_state_dict(state["model"])
        if averaged is not None:
            averaged.module.load_state_dict(state["ema"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step = int(state["step"])
        # A resumed run reports the time of every call that trained it, so
        # an interrupted run's recorded cost is not just its last piece's.
        seconds_before = float(state.get("seconds", 0.0))
        restore_rng_states(state["rng"])
    if dist_info.main:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out_dir / "config.json", wanted, indent=1)
    if config.grad_checkpointing:
        if not hasattr(model, "set_grad_checkpointing"):
            raise LfidError(f"{config.model} has no gradient checkpointing; drop "
                            f"--grad-checkpointing.")
        model.set_grad_checkpointing(True)
    objective = TrainingObjective(model, config.precision, device)
    scored = (objective if averaged is None
              else TrainingObjective(averaged.module, config.precision, device))
    forward_model = objective
    if config.compile:
        # Static shapes: an epoch's last, smaller batch otherwise recompiles
        # with a symbolic batch size, which inductor (torch 2.14.1) failed on
        # for the video CNN in channels-last order ("cannot determine truth
        # value of Relational"); static, it compiles that one size once more.
        forward_model = torch.compile(forward_model, dynamic=False)
    if dist_info.world_size > 1:
        forward_model = nn.parallel.DistributedDataParallel(
            forward_model, device_ids=[device.index] if device.type == "cuda" else None)

    writer = None
    if config.tensorboard and dist_info.main:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise LfidError("--tensorboard needs the tensorboard package: "
                            "pip install 'lfid[tensorboard]' (or pip install tensorboard).") from None

        writer = SummaryWriter(str(out_dir / "tensorboard"))
    if dist_info.main and step:
        _drop_rows_after(out_dir / "metrics.jsonl", step)
    metrics = open(out_dir / "metrics.jsonl", "a") if dist_info.main else None

    def log(row: dict) -> None:
        if metrics is not None:
            metrics.write(json.dumps(row) + "\n")
            metrics.flush()
        if writer is not None:
            for key, value in row.items():
                if isinstance(value, float):
                    writer.add_scalar(f"{row.get('split', 'train')}/{key}", value, row["step"])

    started, interrupted = time.perf_counter(), False

    def save() -> None:
        if dist_info.main:
            _save_checkpoint(last, model, optimizer, scheduler, step, config, averaged,
                             seconds_before + time.perf_counter() - started)

    window_start, window_samples, window_loss = time.perf_counter(), 0, 0.0
    window_parts: dict = {}
    objective.train()
    bar = progress_bar(total=total_steps, initial=step, desc=f"train {config.model}", unit="step",
               disable=not (progress and dist_info.main))
    with StopRequest() as stop:
        while step < total_steps:
            epoch, skip = divmod(step, steps_per_epoch)
            train_data.set_epoch(epoch)
            batches = _epoch_batches(sampler, epoch, config.batch_size, dist_info)[skip:]
            for x, y in device_batches(train_data, batches, device, loader_workers):
                optimizer.zero_grad(set_to_none=True)
                out = accumulate_gradients(forward_model, x, y, step / total_steps,
                                           config.micro_batch)
                loss = out["loss"]
                # Every rank learns whether any rank saw a non-finite loss or a
                # stop request, so all leave together (none hangs in an all-reduce).
                nonfinite, stopping = agree(dist_info, device, not torch.isfinite(loss).item(),
                                            stop.requested)
                if nonfinite:
                    raise LfidError(
                        f"The loss became non-finite ({loss.item()} on rank {dist_info.rank}) at "
                        f"step {step} (lr {scheduler.get_last_lr()[0]:.2e}); lower --lr or set "
                        f"--grad-clip.")
                if config.grad_clip is not None:
                    nn.utils.clip_grad_norm_(trainable, config.grad_clip)
                optimizer.step()
                scheduler.step()
                step += 1
                if averaged is not None:
                    averaged.update(model, step=step)
                bar.update()
                window_samples += len(y) * dist_info.world_size
                window_loss += loss.item()
                for key in ("bce", "dynamics"):
                    if key in out:
                        window_parts[key] = window_parts.get(key, 0.0) + out[key].item()
                if step % config.log_every == 0 or step == total_steps:
                    seconds = time.perf_counter() - window_start
                    steps_in_window = (step - 1) % config.log_every + 1
                    log({"step": step, "epoch": epoch, "split": "train",
                         "loss": window_loss / steps_in_window,
                         **{k: v / steps_in_window for k, v in window_parts.items()},
                         "lr": float(scheduler.get_last_lr()[0]),
                         "samples_per_s": window_samples / max(seconds, 1e-9)})
                    bar.set_postfix(loss=f"{window_loss / steps_in_window:.4f}")
                    window_start, window_samples, window_loss = time.perf_counter(), 0, 0.0
                    window_parts = {}
                finished = step == total_steps
                if step % config.checkpoint_every == 0 or finished:
                    save()
                if stopping or (stop_after_steps is not None and step >= stop_after_steps):
                    save()
                    interrupted = True
                    break
                if finished:
                    break
            if interrupted:
                break
            if dev_data is not None and (step % steps_per_epoch == 0 or step == total_steps):
                log({"step": step, "epoch": epoch, "split": "dev",
                     **evaluate_split(scored, dev_data, dist_info)})
    bar.close()
    test_metrics = None
    if test_data is not None and not interrupted:
        test_metrics = evaluate_split(scored, test_data, dist_info)
        log({"step": step, "split": "test", **test_metrics})
    if metrics is not None:
        metrics.close()
    if writer is not None:
        writer.close()
    summary = {"steps": step, "total_steps": total_steps, "interrupted": interrupted,
               "seconds": round(seconds_before + time.perf_counter() - started, 2),
               "device": str(device), "threads": torch.get_num_threads(),
               "world_size": dist_info.world_size,
               "parameters": sum(p.numel() for p in model.parameters()),
               "checkpoint": str(last), "test": test_metrics}
    if dist_info.main:
        write_json_atomic(out_dir / "summary.json", summary, indent=1)
    if dist_info.owns_group:
        # Every rank leaves together: a rank that exits while another still
        # talks to it over gloo makes the other abort (seen as a SIGABRT).
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return summary
