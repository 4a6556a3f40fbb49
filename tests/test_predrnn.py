"""PredRNN-v2 (written here): shapes, the decoupling loss, the sampling
schedule, and overfitting a few real rollouts."""

from __future__ import annotations

import pytest
import torch

from lfid.data.dataset import PhyreSamples
from lfid.errors import LfidError
from lfid.models.predrnn import (SamplingSchedule, build_predrnn, decoupling_loss, from_patches,
                                 to_patches)


def test_patch_reshape_round_trip_and_paper_shape():
    frames = torch.rand(2, 3, 3, 224, 224)
    patches = to_patches(frames, 8)
    assert patches.shape == (2, 3, 192, 28, 28)
    torch.testing.assert_close(from_patches(patches, 8), frames)


def test_shapes_training_and_inference():
    model = build_predrnn(preset="cpu")
    truth = torch.rand(2, 4, 3, 64, 64)
    predicted, loss = model(truth, use_truth=torch.ones(2, 2, dtype=torch.bool))
    assert predicted.shape == (2, 3, 3, 64, 64) and loss.shape == ()
    from_first_only, _ = model(truth[:, :1])
    assert from_first_only.shape == (2, 3, 3, 64, 64)
    (predicted.square().mean() + loss).backward()
    assert all(p.grad is not None for p in model.parameters())


def test_decoupling_loss_is_0_for_orthogonal_and_1_for_parallel_increments():
    a = torch.zeros(1, 2, 2, 2)
    b = torch.zeros(1, 2, 2, 2)
    a[0, :, 0, 0], b[0, :, 1, 1] = 1.0, 1.0  # disjoint support: orthogonal per channel
    assert decoupling_loss(a, b).item() == pytest.approx(0.0)
    x = torch.randn(3, 4, 5, 5)
    assert decoupling_loss(x, 2.5 * x).item() == pytest.approx(1.0)
    assert decoupling_loss(x, -x).item() == pytest.approx(1.0)


def test_sampling_schedule_values():
    """The window is a fraction of the run (progress in [0, 1])."""
    schedule = SamplingSchedule(start=0.2, stop=0.6, alpha=0.05)
    assert schedule.encoder_probability(0) == 0.5 and schedule.decoder_probability(0) == 0.5
    assert schedule.decoder_probability(0.4) == pytest.approx(0.25)
    assert schedule.encoder_probability(0.25) == pytest.approx(1 - 0.5 * torch.e ** -1)
    assert schedule.encoder_probability(0.7) == 1.0 and schedule.decoder_probability(0.7) == 0.0
    model = build_predrnn(preset="cpu", input_frames=2, predict_frames=3)
    mask = model.sampling_mask(20000, 0.7, schedule, torch.Generator().manual_seed(0))
    assert mask.shape == (20000, 3)
    assert mask[:, 0].all() and not mask[:, 1:].any()  # encoder: truth; decoder: predictions
    mask = model.sampling_mask(20000, 0, schedule, torch.Generator().manual_seed(0))
    assert abs(mask.float().mean().item() - 0.5) < 0.02
    # PredRNN-v2's defaults, as fractions of its 80k-iteration run: a run of
    # any length ends autoregressive, as it is scored.
    default = SamplingSchedule()
    assert (default.start, default.stop) == (25 / 80, 50 / 80)
    assert default.decoder_probability(0.63) == 0.0
    with pytest.raises(LfidError, match="fractions of the run"):
        SamplingSchedule(start=2500, stop=5000)


def test_a_tiny_model_overfits_real_rollouts(tiny_data):
    torch.manual_seed(0)
    data = PhyreSamples(tiny_data["train"], mode="clip", num_frames=4)
    clips, _ = data.__getitems__(list(range(6)))
    model = build_predrnn(preset="cpu")
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(150):
        predicted, decouple = model(clips, use_truth=torch.zeros(6, 2, dtype=torch.bool))
        mse = (predicted - clips[:, 1:]).square().mean()
        optimizer.zero_grad()
        (mse + 0.01 * decouple).backward()
        optimizer.step()
        losses.append(mse.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])
