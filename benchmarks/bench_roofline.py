"""How close the cpu families' training and scoring run to the hardware.

Per cpu family (the pixel ResNet, the video CNN on 1, 4 and 8 frames,
PredRNN-v2, PHYRE's DQN), on synthetic inputs of the cpu preset's shapes:

- training steps/s (forward, backward and Adam on a batch of 32) and scored
  candidates/s (no_grad forward, batches of 256);
- the FLOPs of one training step and of one scored candidate, counted by
  torch's own counter (``torch.utils.flop_counter.FlopCounterMode``), and the
  achieved GFLOP/s;
- beside them, a matmul peak (fp32 GEMM, 2048 x 2048) and a conv peak (the
  trunk's own shape: batch 32, 64 -> 64 channels 3x3 on 16 x 16, forward)
  measured in the same run on the same threads, the ceilings a model's
  kernels could reach here.

    python benchmarks/bench_roofline.py [--threads N] [--seconds 3] [--only pixel,video]
        [--channels-last] [--compile] [--side 64] [--batch 32]

``--side`` and ``--batch`` change the frames' side (the model's image_size)
and the training batch (the demo's sizes: 32 px).

``--channels-last`` and ``--compile`` (inductor's CPU backend) are levers;
``--levers`` measures each family without a lever, with channels_last and
with torch.compile in one run, alternating, and prints each lever's ratio to
the plain model measured beside it.

Run it alone: another process on the cores lowers every figure.
"""

from __future__ import annotations

import argparse
import sys
import time
from types import SimpleNamespace

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from lfid.errors import run_script
from lfid.models import build_model
from lfid.train import TrainingObjective

SIDE, BATCH, SCORE_BATCH = 64, 32, 256
# (label, family, options, input kind, frames)
FAMILIES = (("pixel ResNet (LfI)", "pixel-resnet", {}, "image", 1),
            ("video CNN, 1 frame", "video-resnet", {"num_frames": 1}, "clip", 1),
            ("video CNN, 4 frames (GD)", "video-resnet", {"num_frames": 4}, "clip", 4),
            ("video CNN, 8 frames (GD)", "video-resnet", {"num_frames": 8}, "clip", 8),
            ("PredRNN-v2 (AD part 1)", "predrnn", {}, "clip", 4),
            ("DQN (scene + FiLM)", "dqn", {}, "scene", 1))


def inputs(kind: str, frames: int, batch: int, side: int = SIDE):
    """A batch of the family's input: images, clips or scenes with actions."""
    if kind == "image":
        return torch.rand(batch, 3, side, side)
    if kind == "clip":
        return torch.rand(batch, frames, 3, side, side)
    return SimpleNamespace(scenes=torch.randint(0, 7, (batch, side, side), dtype=torch.uint8),
                           actions=torch.rand(batch, 3))


def timed(step, seconds: float) -> float:
    """Calls per second of ``step`` over about ``seconds`` (after 2 warm-up calls)."""
    step()
    step()
    calls, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        step()
        calls += 1
    return calls / (time.perf_counter() - started)


def flops(step) -> int:
    with FlopCounterMode(display=False) as counter:
        step()
    return counter.get_total_flops()


def peaks(seconds: float) -> tuple:
    """(matmul GFLOP/s, conv GFLOP/s) on these threads."""
    a, b = torch.rand(2048, 2048), torch.rand(2048, 2048)
    matmul = timed(lambda: a @ b, seconds) * 2 * 2048 ** 3
    x, w = torch.rand(BATCH, 64, 16, 16), torch.rand(64, 64, 3, 3)
    conv_flops = flops(lambda: F.conv2d(x, w, padding=1))
    conv = timed(lambda: F.conv2d(x, w, padding=1), seconds) * conv_flops
    return matmul / 1e9, conv / 1e9


def family_rates(family: str, options: dict, kind: str, frames: int, seconds: float,
                 channels_last: bool = False, compiled: bool = False, side: int = SIDE,
                 batch: int = BATCH) -> dict:
    torch.manual_seed(0)
    model = build_model(family, preset="cpu", **options,
                        **({} if side == SIDE else {"image_size": side}))
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    if compiled:
        model = torch.compile(model, dynamic=False)
    objective = TrainingObjective(model, "fp32", torch.device("cpu"))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    x, y = inputs(kind, frames, batch, side), (torch.rand(batch) > 0.5).float()
    if channels_last and kind == "image":
        x = x.contiguous(memory_format=torch.channels_last)

    def train_step():
        loss = objective(x, y, 0.5)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    rates = {"train steps/s": timed(train_step, seconds),
             "train GFLOP/step": flops(train_step) / 1e9}
    if family != "predrnn":  # a predictor is not scored
        scored = inputs(kind, frames, SCORE_BATCH, side)
        model.eval()

        def score():
            with torch.inference_mode():
                model(scored)

        rates["candidates/s"] = timed(score, seconds) * SCORE_BATCH
        rates["score GFLOP/candidate"] = flops(score) / 1e9 / SCORE_BATCH
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--only", default="", help="comma-separated words of the labels to run")
    parser.add_argument("--channels-last", action="store_true")
    parser.add_argument("--compile", action="store_true")
    parser.add_argument("--levers", action="store_true",
                        help="each family plain, channels_last and compiled, side by side")
    parser.add_argument("--side", type=int, default=SIDE, help="frame side in px (default 64)")
    parser.add_argument("--batch", type=int, default=BATCH, help="training batch (default 32)")
    args = parser.parse_args()
    if args.levers:
        return compare_levers(args)
    torch.set_num_threads(args.threads)
    matmul, conv = peaks(args.seconds)
    levers = [n for n, on in (("channels_last", args.channels_last), ("compile", args.compile))
              if on] or ["none"]
    print(f"{args.threads} threads, levers: {', '.join(levers)}; peaks measured here: matmul "
          f"{matmul:.1f} GFLOP/s, conv {conv:.1f} GFLOP/s")
    print(f"| family | train steps/s (batch {args.batch}, {args.side} px) | GFLOP/step | train GFLOP/s | % of conv peak "
          "| scored candidates/s | scoring GFLOP/s |")
    print("|---|---|---|---|---|---|---|")
    words = [w for w in args.only.split(",") if w]
    for label, family, options, kind, frames in FAMILIES:
        if words and not any(w in label for w in words):
            continue
        r = family_rates(family, options, kind, frames, args.seconds, args.channels_last,
                         args.compile, args.side, args.batch)
        train = r["train steps/s"] * r["train GFLOP/step"]
        scored = (f"{r['candidates/s']:,.0f} | {r['candidates/s'] * r['score GFLOP/candidate']:.1f}"
                  if "candidates/s" in r else "– | –")
        print(f"| {label} | {r['train steps/s']:.2f} | {r['train GFLOP/step']:.2f} | {train:.1f} "
              f"| {100 * train / conv:.0f} % | {scored} |", flush=True)


def compare_levers(args) -> None:
    """Each family plain and with each lever, alternated twice (best of 2), in this process."""
    torch.set_num_threads(args.threads)
    words = [w for w in args.only.split(",") if w]
    print(f"{args.threads} threads; ratios to the plain model measured in the same run")
    print("| family | lever | train steps/s | ratio | scored candidates/s | ratio |")
    print("|---|---|---|---|---|---|")
    for label, family, options, kind, frames in FAMILIES:
        if words and not any(w in label for w in words):
            continue
        best = {}
        for _ in range(2):
            for lever in ("plain", "channels_last", "compile"):
                r = family_rates(family, options, kind, frames, args.seconds,
                                 lever == "channels_last", lever == "compile", args.side,
                                 args.batch)
                old = best.get(lever, {})
                best[lever] = {k: max(v, old.get(k, 0.0)) for k, v in r.items()}
        plain = best["plain"]
        for lever, r in best.items():
            scored = (f"{r['candidates/s']:,.0f} | {r['candidates/s'] / plain['candidates/s']:.2f}"
                      if "candidates/s" in r else "– | –")
            print(f"| {label} | {lever} | {r['train steps/s']:.2f} | "
                  f"{r['train steps/s'] / plain['train steps/s']:.2f} | {scored} |", flush=True)


if __name__ == "__main__":
    sys.exit(run_script(main))
