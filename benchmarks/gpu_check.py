"""The paper-scale figures one GPU gives, in at most about 8 minutes.

For the paper's models at the paper preset (random weights: throughput and
memory do not depend on them), through lfid's own training step (the
objective, micro-batch accumulation, gradient checkpointing, Adam):

1. ViT-B/16 at 224 px, batch 128: training samples/s and peak GPU memory.
2. TimeSformer-base, 8 x 224 px clips, global batch 128, with the paper
   preset's memory settings (gradient checkpointing, micro-batches of 32):
   training clips/s and peak memory; and the same without checkpointing, to
   show whether it is needed (an out-of-memory there is reported, not fatal).
3. Inference: ViT-B images/s and TimeSformer clips/s at batch 256 / 64, in
   fp32 as the evaluation scores.

Inputs are synthetic RGB tensors already on the GPU, so this measures the
models, not the loader. Prints one line per figure, and a JSON summary with
``--json PATH``.

Usage: python benchmarks/gpu_check.py [--steps 6] [--json out.json]
       python benchmarks/gpu_check.py --smoke     (tiny shapes, any device: checks the script)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from lfid.errors import run_script
from lfid.models import build_model
from lfid.models.registry import train_defaults
from lfid.train import TrainingObjective, accumulate_gradients, autocast_for


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _peak_gib(device: torch.device) -> float:
    return torch.cuda.max_memory_allocated(device) / 2 ** 30 if device.type == "cuda" else float("nan")


def train_rate(model, shape, batch: int, micro_batch, checkpointing: bool, steps: int,
               device: torch.device, precision: str) -> dict:
    """Samples/s of lfid's training step on synthetic inputs of ``shape``
    (per sample), and the peak memory; warm-up steps excluded."""
    if checkpointing:
        model.set_grad_checkpointing(True)
    model.to(device).train()
    objective = TrainingObjective(model, precision, device)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.rand(batch, *shape, device=device)
    y = (torch.arange(batch, device=device) % 2).float()
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    warmup = 2
    for step in range(warmup + steps):
        if step == warmup:
            _sync(device)
            started = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        accumulate_gradients(objective, x, y, 0.5, micro_batch)
        optimizer.step()
    _sync(device)
    seconds = time.perf_counter() - started
    return {"samples_per_s": steps * batch / seconds, "peak_gib": _peak_gib(device)}


@torch.no_grad()
def inference_rate(model, shape, batch: int, steps: int, device: torch.device) -> float:
    model.to(device).eval()
    x = torch.rand(batch, *shape, device=device)
    with autocast_for("fp32", device):
        for step in range(2 + steps):
            if step == 2:
                _sync(device)
                started = time.perf_counter()
            model(x)
    _sync(device)
    return steps * batch / (time.perf_counter() - started)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=6, help="timed steps per figure")
    parser.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"),
                        help="training precision (auto: bf16 on GPUs that support it)")
    parser.add_argument("--smoke", action="store_true",
                        help="tiny shapes and batches on any device: checks that the script runs")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here too")
    args = parser.parse_args()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.type != "cuda" and not args.smoke:
        print("gpu_check: no CUDA device here; run it on a GPU machine (or pass --smoke to "
              "check the script on this one).", file=sys.stderr)
        return 2
    preset = "cpu" if args.smoke else "paper"
    size = 64 if args.smoke else 224
    batch, clips_batch = (8, 8) if args.smoke else (128, 128)
    tsf_memory = train_defaults("timesformer", "paper")
    micro = 4 if args.smoke else tsf_memory["micro_batch"]
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    vit_label, tsf_label = (("ViT (cpu preset)", "TimeSformer (cpu preset)") if args.smoke
                            else ("ViT-B/16", "TimeSformer-base"))
    figures = {"device": name, "preset": preset, "precision": args.precision}
    print(f"gpu_check on {name}, preset {preset}, {size} px, precision {args.precision}")

    vit = build_model("vit", preset=preset, pretrained=None)
    figures["vit_train"] = train_rate(vit, (3, size, size), batch, None, False, args.steps,
                                      device, args.precision)
    print(f"{vit_label} training, batch {batch}: {figures['vit_train']['samples_per_s']:.0f} "
          f"images/s, peak {figures['vit_train']['peak_gib']:.1f} GiB")
    figures["vit_infer"] = inference_rate(vit, (3, size, size), 2 * batch, args.steps, device)
    print(f"{vit_label} inference (fp32), batch {2 * batch}: {figures['vit_infer']:.0f} images/s")
    del vit
    if device.type == "cuda":
        torch.cuda.empty_cache()

    clip = (8, 3, size, size)
    for label, checkpointing, micro_batch in (("checkpointed", True, micro), ("plain", False, None)):
        tsf = build_model("timesformer", preset=preset, num_frames=8, pretrained=None,
                          sequence_frames=8)
        try:
            result = train_rate(tsf, clip, clips_batch, micro_batch, checkpointing, args.steps,
                                device, args.precision)
            print(f"{tsf_label} 8 x {size} training, global batch {clips_batch}, {label} "
                  f"(micro-batch {micro_batch or clips_batch}): {result['samples_per_s']:.1f} "
                  f"clips/s, peak {result['peak_gib']:.1f} GiB")
        except torch.cuda.OutOfMemoryError:
            result = {"out_of_memory": True}
            print(f"{tsf_label} 8 x {size} training, batch {clips_batch}, {label}: "
                  f"out of memory")
        figures[f"timesformer_train_{label}"] = result
        if checkpointing:
            figures["timesformer_infer"] = inference_rate(tsf, clip, max(1, clips_batch // 2),
                                                          args.steps, device)
            print(f"{tsf_label} inference (fp32), batch {max(1, clips_batch // 2)}: "
                  f"{figures['timesformer_infer']:.1f} clips/s")
        del tsf
        if device.type == "cuda":
            torch.cuda.empty_cache()
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
