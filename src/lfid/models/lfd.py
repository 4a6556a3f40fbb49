"""Learning from approximate dynamics (AD): PredRNN-v2 predicts the next
frames from the first one, TimeSformer classifies [first, predicted...].

Two schedules, both runs of the shared training loop:
    parallel: one ``ad`` run, one optimizer over both networks,
        loss = alpha * dynamics (pixel MSE) + beta * BCE (alpha = beta = 1).
    serial: a ``predrnn`` run trains the predictor on rollouts alone; an
        ``ad`` run with ``pretrained=<that run>`` and ``freeze_predictor=True``
        then trains TimeSformer on its predictions (the predictor's weights
        do not change: it is in eval mode and takes no gradient).

Each model here defines ``objective(x, y, step)``, which the loop calls
through a module so that DDP sees it: a dict with "loss" (what is optimised),
"logits" where there are any, and float components that the run logs
("bce", "dynamics", "decoupling"): the paper's Table 3 quantities.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.errors import LfidError
from lfid.models.predrnn import PredRNN, SamplingSchedule, build_predrnn
from lfid.models.registry import register_model
from lfid.models.timesformer import build_timesformer

DECOUPLING_WEIGHT = 0.01  # PredRNN-v2's weight of the decoupling loss


def predictor_objective(predictor: PredRNN, clips: torch.Tensor, step: int,
                        schedule: SamplingSchedule) -> dict:
    """PredRNN alone on true clips (B, T, 3, H, W): MSE of frames 1..T-1 plus
    the decoupling loss, inputs drawn by reverse scheduled sampling."""
    if clips.shape[1] < predictor.input_frames + predictor.predict_frames:
        raise LfidError(f"PredRNN needs clips of {predictor.input_frames + predictor.predict_frames}"
                        f" frames; train with --input clip --num-frames "
                        f"{predictor.input_frames + predictor.predict_frames}.")
    steps = predictor.input_frames + predictor.predict_frames
    use_truth = predictor.sampling_mask(len(clips), step, schedule).to(clips.device) \
        if predictor.training else None
    predicted, decoupling = predictor(clips[:, :steps], use_truth=use_truth)
    dynamics = F.mse_loss(predicted, clips[:, 1:steps])
    return {"loss": dynamics + DECOUPLING_WEIGHT * decoupling, "logits": None,
                "dynamics": dynamics.detach(), "decoupling": decoupling.detach()}


class PredictorRun(nn.Module):
    """``predrnn`` as a trainable model of the loop (serial schedule, part 1)."""

    input_kind = "clip"

    def __init__(self, predictor: PredRNN, schedule: SamplingSchedule):
        super().__init__()
        self.predictor, self.schedule = predictor, schedule
        self.image_size = predictor.image_size

    def forward(self, first: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> predicted frames (B, predict, 3, H, W)."""
        return self.predictor(first[:, None])[0]

    def objective(self, clips, labels, step) -> dict:
        return predictor_objective(self.predictor, clips, step, self.schedule)


class ApproxDynamicsClassifier(nn.Module):
    """First frame -> PredRNN's frames -> TimeSformer -> one logit.

    Trained on clips (B, T, 3, H, W) (the true future frames are the
    dynamics targets); scored from first frames alone (``scoring_input``).
    """

    input_kind = "clip"
    scoring_input = "image"

    def __init__(self, predictor: PredRNN, classifier: nn.Module, alpha: float = 1.0,
                 beta: float = 1.0, freeze_predictor: bool = False):
        super().__init__()
        self.predictor, self.classifier = predictor, classifier
        self.alpha, self.beta, self.freeze_predictor = alpha, beta, freeze_predictor
        self.image_size = predictor.image_size
        if freeze_predictor:
            self.predictor.requires_grad_(False)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.freeze_predictor:
            self.predictor.eval()  # a frozen predictor never changes, dropout or not
        return self

    def predict_clip(self, first: torch.Tensor) -> tuple:
        """(B, 3, H, W) -> ([first, predicted] (B, 1 + predict, 3, H, W), decoupling)."""
        predicted, decoupling = self.predictor(first[:, None])
        return torch.cat([first[:, None], predicted], dim=1), decoupling

    def forward(self, first: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) first frames -> (B,) logits."""
        clip, _ = self.predict_clip(first)
        return self.classifier(clip)

    def objective(self, clips, labels, step) -> dict:
        steps = self.predictor.input_frames + self.predictor.predict_frames
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze_predictor):
            clip, decoupling = self.predict_clip(clips[:, 0])
        dynamics = F.mse_loss(clip[:, 1:], clips[:, 1:steps])
        logits = self.classifier(clip).float()
        bce = F.binary_cross_entropy_with_logits(logits, labels)
        loss = bce if self.freeze_predictor else (
            self.alpha * dynamics + self.beta * bce + DECOUPLING_WEIGHT * decoupling)
        return {"loss": loss, "logits": logits, "bce": bce.detach(),
                "dynamics": dynamics.detach(), "decoupling": decoupling.detach()}


def _predictor_state(run: str) -> dict:
    from lfid.train import load_checkpoint

    path = Path(run)
    path = path / "checkpoints" / "last.pt" if path.is_dir() else path
    if not path.exists():
        raise LfidError(f"No predictor checkpoint at {path}; train one first with "
                        f"`lfid train --model predrnn --input clip --num-frames 4`.")
    state = load_checkpoint(path)
    if state["model_config"]["name"] != "predrnn":
        raise LfidError(f"{path} is a {state['model_config']['name']} run, not a predrnn run.")
    return {k[len("predictor."):]: v for k, v in state["model"].items() if k.startswith("predictor.")}


@register_model("predrnn")
def build_predictor_run(preset: str = "cpu", pretrained=None, schedule_start: int = 2500,
                        schedule_stop: int = 5000, **overrides) -> nn.Module:
    """predrnn: PredRNN-v2 (written here) trained alone on rollouts (serial AD,
    part 1); reverse scheduled sampling over ``schedule_start..stop`` steps."""
    predictor = build_predrnn(preset=preset, pretrained=pretrained, **overrides)
    return PredictorRun(predictor, SamplingSchedule(start=schedule_start, stop=schedule_stop))


@register_model("ad")
def build_ad(preset: str = "cpu", pretrained: Optional[str] = None,
             freeze_predictor: bool = False, alpha: float = 1.0, beta: float = 1.0,
             classifier_pretrained: Optional[str] = "default", predict_frames: int = 3) -> nn.Module:
    """ad: PredRNN-v2 -> TimeSformer on [first, predicted]; pretrained = a
    predrnn run whose predictor weights to start from (serial schedule)."""
    predictor = build_predrnn(preset=preset, predict_frames=predict_frames)
    if pretrained not in (None, "default"):
        predictor.load_state_dict(_predictor_state(pretrained))
    classifier = build_timesformer(preset=preset, num_frames=1 + predict_frames,
                                   image_size=predictor.image_size,
                                   pretrained=classifier_pretrained)
    return ApproxDynamicsClassifier(predictor, classifier, alpha, beta, freeze_predictor)
