"""A PNG grid of dataset samples, so a person can see what a model sees."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lfid.data.dataset import PhyreSamples
from lfid.report.figures import save_figure
from lfid.sim.frames import to_rgb


def write_sample_grid(root: Path, out_png: Path, rows: int = 8, seed: int = 0) -> Path:
    """One row per sample (half solved, half unsolved where possible): every
    stored frame at 1 s intervals, shown with the scene's bottom at the bottom."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames_stored = int(PhyreSamples(root, verify=False).manifest["config"]["frames"])
    data = PhyreSamples(root, mode="clip", num_frames=frames_stored, verify=False)
    rng = np.random.default_rng(seed)
    positives = np.flatnonzero(data.labels > 0.5)
    negatives = np.flatnonzero(data.labels <= 0.5)
    take_pos = min(len(positives), rows // 2)
    chosen = np.concatenate([rng.choice(positives, take_pos, replace=False),
                             rng.choice(negatives, min(len(negatives), rows - take_pos),
                                        replace=False)]).astype(int)
    frames = data.colour_frames(chosen)                          # (n, T, R, R)
    n, t = frames.shape[:2]
    figure, axes = plt.subplots(n, t, figsize=(1.6 * t, 1.75 * n), squeeze=False)
    for row, index in enumerate(chosen):
        label = "solved" if data.labels[index] > 0.5 else "unsolved"
        action = ", ".join(f"{v:.2f}" for v in data.actions[index])
        for col in range(t):
            axis = axes[row, col]
            axis.imshow(to_rgb(frames[row, col])[::-1], interpolation="nearest")
            axis.set_xticks([])
            axis.set_yticks([])
            if col == 0:
                axis.set_title(f"{data.task_id(index)} [{action}] {label}", fontsize=6, loc="left")
            if row == n - 1:
                axis.set_xlabel(f"t = {col} s", fontsize=7)
    return save_figure(figure, f"{Path(root).name}: {n} samples, first frame (red ball) and rollout",
                 out_png)


def write_prediction_strip(run: Path, root: Path, out_png: Path, rows: int = 4,
                           seed: int = 0) -> Path:
    """Predicted against ground-truth frames for a few samples (the paper's
    predicted-dynamics figure): per sample, a row of true frames at 1 s
    intervals and a row of what the run's PredRNN predicts from the first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from lfid.runs import load_model

    model, config = load_model(run)
    predictor = model.predictor
    steps = predictor.input_frames + predictor.predict_frames
    data = PhyreSamples(root, mode="clip", num_frames=steps, verify=False)
    chosen = np.sort(np.random.default_rng(seed).choice(len(data), min(rows, len(data)),
                                                        replace=False))
    clips, _ = data.__getitems__(chosen)                        # (n, T, 3, R, R)
    with torch.no_grad():
        predicted, _ = predictor(clips[:, :1])                  # (n, T - 1, 3, R, R)
    figure, axes = plt.subplots(2 * len(chosen), steps, figsize=(1.6 * steps, 3.4 * len(chosen)),
                                squeeze=False)
    for row, index in enumerate(chosen):
        label = "solved" if data.labels[index] > 0.5 else "unsolved"
        for col in range(steps):
            for k, image in ((0, clips[row, col]),
                             (1, clips[row, 0] if col == 0 else predicted[row, col - 1])):
                axis = axes[2 * row + k, col]
                axis.imshow(image.clamp(0, 1).permute(1, 2, 0).numpy()[::-1],
                            interpolation="nearest")
                axis.set_xticks([])
                axis.set_yticks([])
                if col == 0:
                    axis.set_ylabel("truth" if k == 0 else "predicted", fontsize=7)
            if row == 0:
                axes[0, col].set_title(f"t = {col} s", fontsize=7)
        axes[2 * row, 0].set_title(f"{data.task_id(index)} {label}", fontsize=6, loc="left")
    return save_figure(figure, f"{Path(run).name}: PredRNN predictions from the first frame", out_png)
