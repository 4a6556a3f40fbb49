"""PredRNN-v2, written here: no maintained package provides it (the authors
publish research code only).

Wang et al., "PredRNN: A Recurrent Neural Network for Spatiotemporal
Predictive Learning" (TPAMI 2022). Stacked spatiotemporal LSTM (ST-LSTM)
cells: each keeps a temporal memory C (along time, per layer) and a
spatiotemporal memory M that zigzags up the stack and on to the next step.
v2 adds the memory-decoupling loss (the increments of C and M, seen through a
shared 1x1 convolution, should be orthogonal) and reverse scheduled sampling.

Frames are cut into patches first: (3, H, W) -> (3 p^2, H/p, W/p), e.g.
224 x 224 x 3 -> 28 x 28 x 192 with p = 8, which keeps the recurrent state
small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.errors import LfidError


def to_patches(frames: torch.Tensor, patch: int) -> torch.Tensor:
    """(B, T, C, H, W) -> (B, T, C p^2, H/p, W/p)."""
    b, t, c, h, w = frames.shape
    if h % patch or w % patch:
        raise LfidError(f"Frame size {h}x{w} is not a multiple of the patch size {patch}.")
    x = frames.reshape(b, t, c, h // patch, patch, w // patch, patch)
    return x.permute(0, 1, 2, 4, 6, 3, 5).reshape(b, t, c * patch * patch, h // patch, w // patch)


def from_patches(patches: torch.Tensor, patch: int) -> torch.Tensor:
    """(B, T, C p^2, H/p, W/p) -> (B, T, C, H, W); the inverse of to_patches."""
    b, t, cp, hp, wp = patches.shape
    c = cp // (patch * patch)
    x = patches.reshape(b, t, c, patch, patch, hp, wp)
    return x.permute(0, 1, 2, 5, 3, 6, 4).reshape(b, t, c, hp * patch, wp * patch)


def decoupling_loss(delta_c: torch.Tensor, delta_m: torch.Tensor) -> torch.Tensor:
    """Mean |cosine| between the two memory increments, per channel over
    positions: 0 when they are orthogonal, 1 when parallel.

    delta_c, delta_m: (B, C, H, W), already through the shared adapter.
    """
    c = F.normalize(delta_c.flatten(2), dim=2)
    m = F.normalize(delta_m.flatten(2), dim=2)
    return (c * m).sum(dim=2).abs().mean()


class SpatioTemporalLSTMCell(nn.Module):
    """One ST-LSTM cell with decoupled memories (PredRNN-v2)."""

    def __init__(self, in_channels: int, hidden: int, filter_size: int, forget_bias: float = 1.0):
        super().__init__()
        pad = filter_size // 2
        self.hidden, self.forget_bias = hidden, forget_bias
        self.conv_x = nn.Conv2d(in_channels, 7 * hidden, filter_size, padding=pad)
        self.conv_h = nn.Conv2d(hidden, 4 * hidden, filter_size, padding=pad)
        self.conv_m = nn.Conv2d(hidden, 3 * hidden, filter_size, padding=pad)
        self.conv_o = nn.Conv2d(2 * hidden, hidden, filter_size, padding=pad)
        self.conv_last = nn.Conv2d(2 * hidden, hidden, 1)

    def forward(self, x, h, c, m):
        """x (B, C_in, H, W); h, c, m (B, hidden, H, W) ->
        h, c, m and the increments (delta_c, delta_m)."""
        i_x, f_x, g_x, i_xp, f_xp, g_xp, o_x = self.conv_x(x).chunk(7, dim=1)
        i_h, f_h, g_h, o_h = self.conv_h(h).chunk(4, dim=1)
        i_m, f_m, g_m = self.conv_m(m).chunk(3, dim=1)
        delta_c = torch.sigmoid(i_x + i_h) * torch.tanh(g_x + g_h)
        c = torch.sigmoid(f_x + f_h + self.forget_bias) * c + delta_c
        delta_m = torch.sigmoid(i_xp + i_m) * torch.tanh(g_xp + g_m)
        m = torch.sigmoid(f_xp + f_m + self.forget_bias) * m + delta_m
        memory = torch.cat([c, m], dim=1)
        h = torch.sigmoid(o_x + o_h + self.conv_o(memory)) * torch.tanh(self.conv_last(memory))
        return h, c, m, delta_c, delta_m


@dataclass(frozen=True)
class SamplingSchedule:
    """Reverse scheduled sampling (PredRNN-v2): the chance that the next input
    is the true frame rather than the model's own prediction, as a function of
    the run's progress (optimizer steps done / total steps, in [0, 1]).

    Input frames after the first (encoder, "reverse"): 0.5 until ``start``,
    then rising as 1 - 0.5 exp(-(progress - start) / ``alpha``) until ``stop``, 1 after.
    Frames the model must predict (decoder): 0.5 until ``start``, falling
    linearly to 0 at ``stop``, 0 after (then it sees only its own predictions,
    as when it is scored).

    The window is a fraction of the run, not a step count, so a short CPU run
    reaches the autoregressive mode as a long one does. The defaults are
    PredRNN-v2's own (r_sampling_step_1 = 25k, r_sampling_step_2 = 50k,
    r_exp_alpha = 5k of an 80k-iteration run).
    """

    start: float = 25 / 80
    stop: float = 50 / 80
    alpha: float = 5 / 80

    def __post_init__(self):
        if not (0 <= self.start < self.stop <= 1 and self.alpha > 0):
            raise LfidError(f"Sampling schedule needs 0 <= start < stop <= 1 and alpha > 0 "
                            f"(fractions of the run), got {self}.")

    def encoder_probability(self, progress: float) -> float:
        if progress < self.start:
            return 0.5
        if progress < self.stop:
            return 1.0 - 0.5 * math.exp(-(progress - self.start) / self.alpha)
        return 1.0

    def decoder_probability(self, progress: float) -> float:
        if progress < self.start:
            return 0.5
        if progress < self.stop:
            return 0.5 - 0.5 * (progress - self.start) / (self.stop - self.start)
        return 0.0


class PredRNN(nn.Module):
    """PredRNN-v2: ``input_frames`` given frames -> ``predict_frames`` more.

    Args:
        num_layers, hidden, filter_size: the ST-LSTM stack (the paper's AD
            model: 4 layers x 224 channels, filter 5).
        patch: patch size of the frame reshape (8 at 224 px).
        image_size: H = W of the frames.
    """

    def __init__(self, num_layers: int = 4, hidden: int = 224, filter_size: int = 5,
                 patch: int = 8, image_size: int = 224, input_frames: int = 1,
                 predict_frames: int = 3, channels: int = 3):
        super().__init__()
        if image_size % patch:
            raise LfidError(f"image_size {image_size} is not a multiple of patch {patch}.")
        self.patch, self.image_size = patch, image_size
        self.input_frames, self.predict_frames = input_frames, predict_frames
        self.hidden = hidden
        frame_channels = channels * patch * patch
        self.cells = nn.ModuleList(
            SpatioTemporalLSTMCell(frame_channels if k == 0 else hidden, hidden, filter_size)
            for k in range(num_layers))
        self.to_frame = nn.Conv2d(hidden, frame_channels, 1, bias=False)
        self.adapter = nn.Conv2d(hidden, hidden, 1, bias=False)  # shared, for the decoupling loss

    def forward(self, frames: torch.Tensor, use_truth: torch.Tensor | None = None) -> tuple:
        """Predict frames 1..T-1 one step ahead.

        frames: (B, T, 3, H, W) with T = input_frames + predict_frames during
            training (the truth), or (B, input_frames, 3, H, W) at inference.
        use_truth: bool (B, S - 1) with S = input_frames + predict_frames - 1
            steps: where True, step j + 1 reads the true frame j + 1 instead
            of its own prediction (scheduled sampling); None: the true input
            frames, then its own predictions.
        Returns (predicted frames 1..S (B, S, 3, H, W), decoupling loss).
        """
        patches = to_patches(frames, self.patch)
        b, _, _, hp, wp = patches.shape
        steps = self.input_frames + self.predict_frames - 1
        zeros = patches.new_zeros(b, self.hidden, hp, wp)
        h = [zeros] * len(self.cells)
        c = [zeros] * len(self.cells)
        m = zeros
        outputs, decouple = [], []
        previous = None
        for t in range(steps):
            if t == 0:
                x = patches[:, 0]
            else:
                truth_available = t < patches.shape[1]
                if use_truth is None:
                    take_truth = t < self.input_frames and truth_available
                    x = patches[:, t] if take_truth else previous
                else:
                    if not truth_available:
                        raise LfidError("use_truth needs the true frames of every step.")
                    mask = use_truth[:, t - 1].to(patches.dtype).view(b, 1, 1, 1)
                    x = mask * patches[:, t] + (1 - mask) * previous
            for k, cell in enumerate(self.cells):
                h[k], c[k], m, delta_c, delta_m = cell(x if k == 0 else h[k - 1], h[k], c[k], m)
                decouple.append(decoupling_loss(self.adapter(delta_c), self.adapter(delta_m)))
            previous = self.to_frame(h[-1])
            outputs.append(previous)
        predicted = from_patches(torch.stack(outputs, dim=1), self.patch)
        return predicted, torch.stack(decouple).mean()

    def sampling_mask(self, batch: int, progress: float, schedule: SamplingSchedule,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """bool (batch, S - 1) for ``forward`` at this point of the run
        (progress in [0, 1]): input frames after the first are true with the
        schedule's encoder probability, frames to predict with its decoder one."""
        steps = self.input_frames + self.predict_frames - 1
        probabilities = torch.tensor(
            [schedule.encoder_probability(progress) if j + 1 < self.input_frames
             else schedule.decoder_probability(progress) for j in range(steps - 1)])
        return torch.rand(batch, steps - 1, generator=generator) < probabilities


PRESETS = {
    # The paper's AD predictor: 4 layers x 224 hidden, filter 5, patch 8 at 224 px.
    "paper": dict(num_layers=4, hidden=224, filter_size=5, patch=8, image_size=224),
    "cpu": dict(num_layers=2, hidden=16, filter_size=3, patch=4, image_size=64),
}


def build_predrnn(preset: str = "cpu", pretrained=None, **overrides) -> PredRNN:
    """A PredRNN-v2 from a preset (the registry's ``predrnn`` wraps it for training)."""
    if preset not in PRESETS:
        raise LfidError(f"Unknown preset {preset!r} for predrnn; choose paper or cpu.")
    if pretrained not in (None, "default"):
        raise LfidError("predrnn has no pretrained weights; train it (the serial AD schedule).")
    return PredRNN(**{**PRESETS[preset], **overrides})
