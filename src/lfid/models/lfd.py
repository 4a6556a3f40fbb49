"""Learning from approximate dynamics (AD): PredRNN-v2 predicts the next
frames from the first one, a video classifier (the paper's TimeSformer, or
the cpu scale's ``video-resnet``) classifies [first, predicted...].

Two schedules, both runs of the shared training loop:
    parallel: one ``ad`` run, one optimizer over both networks,
        loss = alpha * dynamics (pixel MSE) + beta * BCE (alpha = beta = 1).
    serial: a ``predrnn`` run trains the predictor on rollouts alone; an
        ``ad`` run with ``pretrained=<that run>`` and ``freeze_predictor=True``
        then trains TimeSformer on its predictions (the predictor's weights
        do not change: it is in eval mode and takes no gradient).

Both schedules train the predictor with reverse scheduled sampling (the
paper uses it in both), over a window that is a fraction of the run.

Each model here defines ``objective(x, y, progress)`` (progress = optimizer
steps done / the run's total, in [0, 1]), which the loop calls through a
module so that DDP sees it: a dict with "loss" (what is optimised), "logits"
where there are any, and float components that the run logs ("bce",
"dynamics", "decoupling"): the paper's Table 3 quantities.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.checkpoints import checkpoint_path, load_checkpoint, scored_weights
from lfid.errors import LfidError
from lfid.models.predrnn import PredRNN, SamplingSchedule, build_predrnn
from lfid.models.registry import build_model, register_model
from lfid.models.timesformer import PAPER_MEMORY
from lfid.models.schema import (IMAGE_SIZE, PRESET, choice, flag, integer, nested, number,
                                weights_source)
from lfid.train_config import AD_CLASSIFIER, VIDEO_CLASSIFIERS

DECOUPLING_WEIGHT = 0.01  # PredRNN-v2's weight of the decoupling loss


def predict_from_truth(predictor: PredRNN, clips: torch.Tensor, progress: float,
                       schedule: SamplingSchedule) -> tuple:
    """True clips (B, T, 3, H, W) -> (predicted frames 1..S (B, S, 3, H, W),
    decoupling loss, dynamics MSE against the true frames 1..S).

    In training mode the inputs are drawn by reverse scheduled sampling at
    this ``progress``; in eval mode the predictor sees the true input frames
    and then only its own predictions (as when it is scored)."""
    steps = predictor.input_frames + predictor.predict_frames
    if clips.shape[1] < steps:
        raise LfidError(f"PredRNN needs clips of {steps} frames; train with --input clip "
                        f"--num-frames {steps}.")
    use_truth = predictor.sampling_mask(len(clips), progress, schedule).to(clips.device) \
        if predictor.training else None
    predicted, decoupling = predictor(clips[:, :steps], use_truth=use_truth)
    return predicted, decoupling, F.mse_loss(predicted, clips[:, 1:steps])


def predictor_objective(predictor: PredRNN, clips: torch.Tensor, progress: float,
                        schedule: SamplingSchedule) -> dict:
    """PredRNN alone on true clips (B, T, 3, H, W): MSE of frames 1..T-1 plus
    the decoupling loss, inputs drawn by reverse scheduled sampling."""
    _, decoupling, dynamics = predict_from_truth(predictor, clips, progress, schedule)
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

    def objective(self, clips, labels, progress) -> dict:
        return predictor_objective(self.predictor, clips, progress, self.schedule)


class ApproxDynamicsClassifier(nn.Module):
    """First frame -> PredRNN's frames -> TimeSformer -> one logit.

    Trained on clips (B, T, 3, H, W) (the true future frames are the
    dynamics targets); scored from first frames alone (registered with
    ``scores_from="image"``).
    """

    input_kind = "clip"

    def __init__(self, predictor: PredRNN, classifier: nn.Module, alpha: float = 1.0,
                 beta: float = 1.0, freeze_predictor: bool = False,
                 schedule: SamplingSchedule = SamplingSchedule()):
        super().__init__()
        self.predictor, self.classifier = predictor, classifier
        self.alpha, self.beta, self.freeze_predictor = alpha, beta, freeze_predictor
        self.schedule = schedule
        self.image_size = predictor.image_size
        self.resolved_config = {"classifier_config": dict(getattr(classifier, "resolved_config", {}))}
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

    def set_grad_checkpointing(self, enable: bool = True) -> None:
        if not hasattr(self.classifier, "set_grad_checkpointing"):
            raise LfidError(f"AD's {type(self.classifier).__name__} classifier has no gradient "
                            f"checkpointing; drop --grad-checkpointing.")
        self.classifier.set_grad_checkpointing(enable)

    def objective(self, clips, labels, progress) -> dict:
        if self.freeze_predictor:  # serial: the trained predictor, autoregressive as when scored
            with torch.no_grad():
                predicted, decoupling, dynamics = predict_from_truth(
                    self.predictor, clips, progress, self.schedule)
        else:  # parallel: trained jointly, with reverse scheduled sampling like the serial one
            predicted, decoupling, dynamics = predict_from_truth(
                self.predictor, clips, progress, self.schedule)
        clip = torch.cat([clips[:, :1], predicted], dim=1)
        logits = self.classifier(clip).float()
        bce = F.binary_cross_entropy_with_logits(logits, labels)
        loss = bce if self.freeze_predictor else (
            self.alpha * dynamics + self.beta * bce + DECOUPLING_WEIGHT * decoupling)
        return {"loss": loss, "logits": logits, "bce": bce.detach(),
                "dynamics": dynamics.detach(), "decoupling": decoupling.detach()}


def _predictor_state(run: str) -> dict:
    """The PredRNN weights of a predrnn run: a run folder, an exported folder
    (``lfid export``) or ``hf:OWNER/NAME`` in the local Hugging Face cache."""
    from lfid.hub import export_weights, is_export, resolve_run

    path = resolve_run(run)
    if is_export(path):
        config, weights = export_weights(path)
    else:
        path = checkpoint_path(Path(path))
        if not path.exists():
            raise LfidError(f"No predictor checkpoint at {path}; train one first with "
                            f"`lfid train --model predrnn --input clip --num-frames 4`.")
        state = load_checkpoint(path)
        config, weights = state["model_config"], scored_weights(state)
    if not isinstance(config, dict) or config.get("name") != "predrnn":
        found = config.get("name") if isinstance(config, dict) else None
        raise LfidError(f"{path} is a {found!r:.40} run, not a predrnn run.")
    return {k[len("predictor."):]: v for k, v in weights.items() if k.startswith("predictor.")}


FRACTION = number(0.0, 1.0)
# PredRNN-v2's sizes (predrnn.PRESETS), bounded past the paper's predictor.
PREDICTOR_SIZES = {"num_layers": integer(1, 16), "hidden": integer(1, 1024),
                   "filter_size": integer(1, 15), "patch": integer(1, 64),
                   "image_size": IMAGE_SIZE, "input_frames": integer(1, 16),
                   "predict_frames": integer(1, 16), "channels": integer(1, 16)}
PREDICTOR_SCHEMA = {"preset": PRESET, "pretrained": weights_source(),
                    "schedule_start": FRACTION, "schedule_stop": FRACTION, **PREDICTOR_SIZES}
AD_SCHEMA = {"preset": PRESET, "pretrained": weights_source(), "freeze_predictor": flag(),
             "alpha": number(0.0, 1e6), "beta": number(0.0, 1e6),
             "classifier_pretrained": weights_source(), "predict_frames": integer(1, 16),
             "image_size": IMAGE_SIZE, "schedule_start": FRACTION, "schedule_stop": FRACTION,
             "classifier_config": nested("classifier", AD_CLASSIFIER), "classifier": choice(*VIDEO_CLASSIFIERS)}


@register_model("predrnn", schema=PREDICTOR_SCHEMA)
def build_predictor_run(preset: str = "cpu", pretrained=None, schedule_start: float = 25 / 80,
                        schedule_stop: float = 50 / 80, **overrides) -> nn.Module:
    """predrnn: PredRNN-v2 (written here) trained alone on rollouts (serial AD,
    part 1); reverse scheduled sampling from ``schedule_start`` to
    ``schedule_stop`` (fractions of the run)."""
    predictor = build_predrnn(preset=preset, pretrained=pretrained, **overrides)
    return PredictorRun(predictor, SamplingSchedule(start=schedule_start, stop=schedule_stop))


# AD's classifier is a TimeSformer at the paper scale: it trains with its memory settings.
@register_model("ad", scores_from="image", schema=AD_SCHEMA,
                train_defaults={"paper": PAPER_MEMORY})
def build_ad(preset: str = "cpu", pretrained: Optional[str] = None,
             freeze_predictor: bool = False, alpha: float = 1.0, beta: float = 1.0,
             classifier_pretrained: Optional[str] = "default", predict_frames: int = 3,
             schedule_start: float = 25 / 80, schedule_stop: float = 50 / 80,
             classifier_config: Optional[dict] = None,
             classifier: str = AD_CLASSIFIER, image_size: Optional[int] = None) -> nn.Module:
    """ad: PredRNN-v2 -> a video classifier on [first, predicted]; pretrained =
    a predrnn run whose predictor weights to start from (serial schedule).

    image_size: the frames' side for both (default: the preset's); a serial
        AD takes its predictor from a predrnn run trained at that size (the
        convolutions' weights would load from any size).

    classifier: "timesformer" (the paper's; clips padded to its sequence, 8 at
        the paper preset) or "video-resnet" (the cpu scale's video CNN).
    classifier_config: the classifier's options (a rebuild passes the
        resolved ones)."""
    if classifier not in VIDEO_CLASSIFIERS:
        raise LfidError(f"AD's classifier is one of {', '.join(VIDEO_CLASSIFIERS)}, got "
                        f"{classifier!r}.")
    sizes = {} if image_size is None else {"image_size": image_size}
    predictor = build_predrnn(preset=preset, predict_frames=predict_frames, **sizes)
    if pretrained not in (None, "default"):
        try:
            predictor.load_state_dict(_predictor_state(pretrained))
        except RuntimeError as error:
            raise LfidError(f"The predictor of {pretrained} does not fit this AD's PredRNN "
                            f"({str(error).splitlines()[0][:120]}); pass a predrnn run of the "
                            f"same preset.") from None
    options = {"preset": preset, "num_frames": 1 + predict_frames,
               "image_size": predictor.image_size, "pretrained": classifier_pretrained,
               **(classifier_config or {})}
    network = build_model(classifier, **options)
    schedule = SamplingSchedule(start=schedule_start, stop=schedule_stop)
    return ApproxDynamicsClassifier(predictor, network, alpha, beta, freeze_predictor, schedule)
