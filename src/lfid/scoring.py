"""Scorers that put a trained model into the AUCCESS protocol.

A ModelScorer loads a run's checkpoint and scores candidate actions from
what the model was trained on: the first frame (image models: the pool
renders it with a single simulator step, so no candidate is rolled out),
the rollout at 1 s intervals (clip models on ground-truth dynamics), or the
task's initial scene with the action as numbers (DQN: the scene's features
are computed once per task, then each candidate's head). Frames go through
the same downsampling and palette as the training data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

import torch
import torch.nn.functional as F

from lfid.errors import LfidError
from lfid.sim.clips import pad_rollouts
from lfid.data.dataset import frames_to_tensor, mirror_actions
from lfid.sim.frames import downsample
from lfid.evaluate import NEEDS_FIRST_FRAMES, NEEDS_ROLLOUTS, model_needs, task_scenes
from lfid.models.registry import scoring_input
from lfid.runs import load_model
from lfid.train import autocast_for, pick_device


class ModelScorer:
    """Scores = the model's logits for P(solved | input).

    Args:
        run: a run folder (or checkpoint file) written by ``lfid train``, an
            exported folder (``lfid export``) or ``hf:OWNER/NAME``.
        batch_size: candidates per forward pass.
        precision: "fp32" (default) or "bf16"/"auto" (bf16 on GPUs that
            support it). Scores are ranked, so they are computed in fp32: in
            bf16, logits between 4 and 8 step by 0.03 and many of the 10,000
            candidates tie, leaving the order to the candidate index. The
            precision is part of the evaluation's fingerprint.
        mirror: the mean logit of each input and its left-right mirror.
        channels_last: the model in channels-last memory order (faster CPU
            convolutions; scores equal to float rounding, so it is part of the
            evaluation's fingerprint where on); None: as the run trained.
    """

    def __init__(self, run: Path, batch_size: int = 256, precision: str = "fp32",
                 mirror: bool = False, channels_last: Optional[bool] = None):
        from lfid.hub import hub_spec, resolve_run

        hub = hub_spec(run)
        run = resolve_run(run)  # hf:OWNER/NAME -> its snapshot in the local cache
        # A Hub run is named by its repo and the snapshot's commit, not by
        # the cache folder it sits in.
        self.hub = None if hub is None else {"repo": hub[0], "revision": Path(run).name}
        self.device = pick_device()
        self.model, self.config = load_model(run, device=self.device)
        self.channels_last = bool(self.config.channels_last if channels_last is None
                                  else channels_last)
        if self.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        # Test-time mirroring: the mean logit of the input and its left-right
        # mirror, for a model trained on mirrored scenes (augment), which
        # obey the same physics and keep their labels.
        self.mirror = bool(mirror)
        self.run = Path(run)
        self.name = f"{self.config.model}:{self.run.name}" if self.hub is None else (
            f"{self.config.model}:hf:{self.hub['repo']}")
        # What the model reads when it scores: AD models predict their own
        # frames from the first one; GD models read simulated rollouts.
        self.scoring_input = scoring_input(self.config.model, self.config.input)
        self.needs = model_needs(self.scoring_input, self.config.num_frames)
        self.batch_size, self.precision = batch_size, precision
        self.resolution = int(self.model.image_size)  # the pool's workers downsample to it
        self.max_frames = self.config.num_frames

    def describe(self) -> dict:
        described = {"name": self.name, "run": str(self.run), "model": self.model.lfid_config,
                     "input": self.config.input, "num_frames": self.config.num_frames,
                     "precision": self.precision}
        if self.mirror:  # only where set, so earlier evaluations keep their fingerprints
            described["mirror"] = True
        if self.channels_last:
            described["channels_last"] = True
        if self.hub is not None:
            described["hub"] = dict(self.hub)
        return described

    def _colour_frames(self, inputs) -> np.ndarray:
        """uint8 (N, T, R, R) model inputs from the pool's FirstFrames/Rollouts
        (at 256 px where a caller did not ask the pool for our resolution)."""
        if self.needs == NEEDS_FIRST_FRAMES:
            frames = inputs.frames[:, None]
        else:
            t = self.config.num_frames
            size = next((f.shape[-1] for f in inputs.frames if len(f)), self.resolution)
            frames = pad_rollouts(inputs.frames, t, size)  # invalid: blank
        if frames.shape[-1] != self.resolution:
            frames = downsample(frames, self.resolution)
        return frames

    @torch.no_grad()
    def _score_scenes(self, task_ids, actions, inputs) -> np.ndarray:
        """DQN: each task's trunk once, then its candidates' heads in batches."""
        task_ids = np.asarray(task_ids)
        views = [np.asarray(actions, np.float32)]
        if self.mirror:  # the mirrored scene with the mirrored actions
            views.append(mirror_actions(views[0]))
        scores = np.zeros(len(task_ids))
        for task_id, scene in zip(inputs.task_ids, inputs.scenes):
            rows = np.flatnonzero(task_ids == task_id)
            for view, view_actions in enumerate(views):
                seen = np.ascontiguousarray(scene[:, ::-1] if view else scene)
                with autocast_for(self.precision, self.device):
                    features = self.model.embed(torch.from_numpy(seen[None]).to(self.device))
                    for start in range(0, len(rows), self.batch_size):
                        part = rows[start:start + self.batch_size]
                        logits = self.model.head(
                            features, torch.from_numpy(view_actions[part]).to(self.device))
                        scores[part] += logits.float().cpu().numpy() / len(views)
        return scores

    @torch.no_grad()
    def score(self, task_ids, candidate_indices, actions, inputs) -> np.ndarray:
        if self.scoring_input == "scene":
            return self._score_scenes(task_ids, actions, inputs)
        frames = self._colour_frames(inputs)
        scores = np.empty(len(frames))
        for start in range(0, len(frames), self.batch_size):
            x = frames_to_tensor(frames[start:start + self.batch_size]).to(self.device)
            if self.scoring_input == "image":
                x = x[:, 0]
            with autocast_for(self.precision, self.device):
                logits = self.model(x).float()
                if self.mirror:
                    logits = (logits + self.model(x.flip(-1)).float()) / 2
            scores[start:start + len(x)] = logits.cpu().numpy()
        return scores


class DegradedClipScorer(ModelScorer):
    """A clip model scored on degraded dynamics (exp5): each candidate's clip
    comes from ``lfid.degrade.degraded_clips`` instead of its true rollout.
    Statuses that the perturbed rollouts show are not the candidates' own,
    so only what the true actions revealed (their validity, or the true
    rollout of the visual kinds) spares an attempt's simulation."""

    def __init__(self, run: Path, degradation, batch_size: int = 256, precision: str = "fp32"):
        super().__init__(run, batch_size=batch_size, precision=precision)
        if self.needs != NEEDS_ROLLOUTS:
            raise ValueError(f"{self.name} does not read rollouts; only a GD model on 2 or more "
                             f"frames can be degraded.")
        self.degradation = degradation
        self.name = f"{self.name}:{degradation.kind}-{degradation.level:g}"

    def describe(self) -> dict:
        return {**super().describe(), "degradation": self.degradation.to_json()}

    def fetch(self, pool, task_ids, candidate_indices, actions):
        from lfid.degrade import degraded_clips

        return degraded_clips(pool, self.degradation, task_ids, actions, candidate_indices,
                              self.config.num_frames, self.resolution)

    def _colour_frames(self, inputs) -> np.ndarray:
        return inputs.frames


class OnlineDqnScorer(ModelScorer):
    """PHYRE's DQN-O: the DQN fine-tuned on each test task's attempts once the
    task ends (``lfid.online``), as its ``DQNAgent.real_eval`` with
    ``--dqn-finetune-iterations`` does (5 on both cross setups): every valid
    attempt of the task in one batch with its task's scene, ``iterations``
    Adam updates of the binary cross-entropy at ``lr`` (PHYRE: 1e-4, a fresh
    optimizer per task), the network in training mode meanwhile (its batch
    norms too), then back to evaluation mode for the next task's ranking.
    The run's own weights on disk are never touched: the scorer holds a copy.
    """

    online = True

    def __init__(self, run: Path, finetune_iterations: int = 5, lr: float = 1e-4,
                 batch_size: int = 256, precision: str = "fp32"):
        super().__init__(run, batch_size=batch_size, precision=precision)
        if self.scoring_input != "scene":
            raise LfidError(f"{self.name} ranks {self.scoring_input} input; only a DQN run "
                            f"(the scene and the action as numbers) can be fine-tuned online.")
        if not isinstance(finetune_iterations, int) or isinstance(finetune_iterations, bool) \
                or not 1 <= finetune_iterations <= 1000:
            raise LfidError(f"DQN-O's fine-tune iterations must be an integer from 1 to 1000, "
                            f"got {finetune_iterations!r}.")
        if not isinstance(lr, float) or not 0 < lr <= 1:
            raise LfidError(f"DQN-O's learning rate must be a number in (0, 1], got {lr!r}.")
        self.finetune_iterations, self.lr = finetune_iterations, lr
        self.name = self.name.replace(":", "-o:", 1)  # dqn-o:RUN

    def describe(self) -> dict:
        return {**super().describe(), "online": {"finetune_iterations": self.finetune_iterations,
                                                 "lr": self.lr}}

    def observe(self, pool, task_id, candidate_indices, actions, statuses) -> None:
        valid = np.asarray(statuses) != 0
        if not valid.any():
            return
        scene = task_scenes(pool, [task_id], self.resolution).scenes  # uint8 (1, R, R)
        scenes = torch.from_numpy(np.ascontiguousarray(scene)).to(self.device)
        chosen = torch.from_numpy(np.asarray(actions, np.float32)[valid]).to(self.device)
        solved = torch.from_numpy((np.asarray(statuses)[valid] > 0).astype(np.float32))
        optimizer = torch.optim.Adam(self.model.parameters(), lr=self.lr)
        self.model.train()
        with torch.enable_grad():
            for _ in range(self.finetune_iterations):
                optimizer.zero_grad()
                logits = self.model.head(self.model.embed(scenes), chosen)
                F.binary_cross_entropy_with_logits(logits, solved.to(self.device)).backward()
                optimizer.step()
        self.model.eval()
