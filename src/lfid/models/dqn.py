"""PHYRE's DQN: a ResNet-18 on the initial scene, the action injected by FiLM.

PHYRE's own learned baseline (facebookresearch/phyre, agents/nets.py
``ResNet18FilmAction`` at the defaults its DQN ran with: FiLM before the last
stage, an action network of one hidden layer of 256). The scene without the
ball enters as one channel per palette colour (one-hot), through ResNet-18's
stem and first three stages. The action (x, y, radius) goes through a small
network (six numbers for PHYRE-2B's two balls) to a per-channel scale and
shift of those features (FiLM:
``features * scale + shift``); the fourth stage, a global max pool and a
linear layer give one logit.

``pixel-resnet`` is the same trunk given the action the LfI way, as the red
ball drawn into the first frame (RGB, 3 channels), with no FiLM: the pair
asks whether the action is better given as pixels or as numbers, on the
same data and trunk (exp4).

Only the last stage depends on the action, so scoring a task's candidates
runs the trunk once (``embed``) and the action-conditioned head per
candidate (``head``), as PHYRE's ``eval_actions`` does.

The residual trunk is timm's ResNet with resnet18's topology
(``lfid.models.resnet_trunk``, shared with the video CNN); the FiLM head is
PHYRE's design, which no maintained library ships, so it is written here.
Presets: ``paper`` is ResNet-18 at PHYRE's widths on the 256 px scene, from
random init as PHYRE trained it; ``cpu`` the same topology with its stages
at a quarter of the widths (behind a 64-wide stem: ``lfid.models.resnet_trunk``)
on 64 px scenes.
"""

from __future__ import annotations

from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from lfid.errors import LfidError
from lfid.models.registry import register_model
from lfid.models.schema import (IMAGE_SIZE, PRESET, RESNET_CHANNELS, STEM, choice, flag, integer,
                                weights_source)
from lfid.models.resnet_trunk import resnet18_architecture, resnet18_trunk, with_resolved_config
from lfid.sim.frames import PALETTE

NUM_COLOURS = len(PALETTE)
ACTION_DIMS = 3  # (x, y, radius): PHYRE-B; PHYRE-2B's two balls give 6
PRESETS = {
    "paper": dict(image_size=256, channels=(64, 128, 256, 512)),
    "cpu": dict(image_size=64, channels=(16, 32, 64, 128)),
}
# PHYRE's stem (agents/nets.py ResNet18FilmAction): the scene as 7 one-hot
# channels (phyre.NUM_COLORS; the palette's eighth colour, light red, never
# appears in a task's initial scene) into a conv1 at PyTorch's default
# initialisation, where the rest of torchvision's ResNet-18 keeps its own
# (Kaiming normal, as timm's). The paper preset takes it; the cpu preset keeps
# the 8 channels and timm's conv1 its archived runs were trained with.
PHYRE_STEM = {"paper": True, "cpu": False}
PHYRE_COLOURS = 7


class ActionFilm(nn.Module):
    """Actions (B, D) -> a scale and a shift per feature channel, each (B, C, 1, 1):
    ``layers`` ReLU layers of ``hidden`` units, then one linear layer to 2C."""

    def __init__(self, channels: int, hidden: int = 256, layers: int = 1,
                 action_dims: int = ACTION_DIMS):
        super().__init__()
        sizes = [action_dims] + [hidden] * layers
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes, sizes[1:]))
        self.out = nn.Linear(sizes[-1], 2 * channels)

    def forward(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """features (B or 1, C, h, w), actions (B, D) -> (B, C, h, w)."""
        x = actions
        for layer in self.hidden:
            x = F.relu(layer(x))
        scale, shift = self.out(x)[:, :, None, None].chunk(2, dim=1)
        return features * scale + shift


class FilmResNet(nn.Module):
    """(scenes uint8 (B, R, R), actions float32 (B, D)) -> (B,) logits (D = 3 per ball).

    Takes a ``lfid.data.dataset.SceneActions`` batch in training; scoring
    calls ``embed`` once per task and ``head`` per batch of candidates.
    """

    input_kind = "scene"

    def __init__(self, image_size: int, channels: tuple, action_hidden: int = 256,
                 action_layers: int = 1, action_dims: int = ACTION_DIMS,
                 phyre_stem: bool = False):
        super().__init__()
        self.colours = PHYRE_COLOURS if phyre_stem else NUM_COLOURS
        trunk = resnet18_trunk(self.colours, channels)
        if phyre_stem:
            trunk.conv1.reset_parameters()  # nn.Conv2d's own init, as PHYRE's fresh conv1
        self.stem = nn.Sequential(trunk.conv1, trunk.bn1, trunk.act1, trunk.maxpool)
        self.stages = nn.Sequential(trunk.layer1, trunk.layer2, trunk.layer3)
        self.last_stage = trunk.layer4
        self.film = ActionFilm(channels[2], action_hidden, action_layers, action_dims)
        self.reason = nn.Linear(channels[3], 1)
        self.image_size = int(image_size)

    def embed(self, scenes: torch.Tensor) -> torch.Tensor:
        """uint8 colour indices (B, R, R) -> features before FiLM (B, C3, R/16, R/16)."""
        # With PHYRE's stem the eighth colour (light red) has no channel.
        onehot = F.one_hot(scenes.long(), NUM_COLOURS)[..., :self.colours].permute(0, 3, 1, 2)
        return self.stages(self.stem(onehot.to(self.reason.weight.dtype)))

    def head(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """features (B or 1, C3, h, w) and actions float32 (B, D) -> (B,) logits;
        one task's features (1, ...) serve all its candidates."""
        x = self.last_stage(self.film(features, actions.to(features.dtype)))
        return self.reason(F.adaptive_max_pool2d(x, 1).flatten(1)).squeeze(-1)

    def forward(self, batch) -> torch.Tensor:
        return self.head(self.embed(batch.scenes), batch.actions)


class PixelResNet(nn.Module):
    """The DQN's trunk on first frames with the ball drawn in (LfI):
    (B, 3, R, R) RGB in [0, 1] -> (B,) logits; all four stages, a global max
    pool and a linear layer, as the DQN's head after FiLM."""

    input_kind = "image"

    def __init__(self, image_size: int, channels: tuple, stem: str = "wide"):
        super().__init__()
        self.trunk = resnet18_trunk(3, channels, stem)
        self.reason = nn.Linear(channels[3], 1)
        self.image_size = int(image_size)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        features = self.trunk.forward_features(images)
        return self.reason(F.adaptive_max_pool2d(features, 1).flatten(1)).squeeze(-1)


TRUNK_SCHEMA = {"preset": PRESET, "image_size": IMAGE_SIZE, "channels": RESNET_CHANNELS,
                "pretrained": weights_source()}
PIXEL_SCHEMA = {**TRUNK_SCHEMA, "stem": STEM}
DQN_SCHEMA = {**TRUNK_SCHEMA, "action_hidden": integer(1, 4096), "action_layers": integer(0, 16),
              "action_dims": choice(3, 6), "phyre_stem": flag(nullable=True)}


# PHYRE's own recipe for its DQN at the paper scale (facebookresearch/phyre
# agents/run_experiment.py, DQN_BASE_ARGS, with neural_agent.train): 100,000
# updates of batch 64, half solved and half unsolved (--dqn-balance-classes=1),
# Adam 3e-4 annealed by a cosine to 0 over the updates (--dqn-cosine-scheduler=1),
# no warm-up, clipping or mirroring. Each batch draws its 32 solved and 32
# unsolved samples with replacement, and it trains in fp32, as PHYRE's did.
PHYRE_DQN_RECIPE = dict(max_steps=100_000, batch_size=64, lr=3e-4, lr_min=0.0, warmup=0.0,
                        grad_clip=None, balanced=True, balanced_draws=True, augment=False,
                        precision="fp32")


@register_model("dqn", schema=DQN_SCHEMA, train_defaults={"paper": PHYRE_DQN_RECIPE})
def build_dqn(preset: str = "cpu", image_size: Optional[int] = None,
              channels: Optional[tuple] = None, action_hidden: int = 256,
              action_layers: int = 1, pretrained: Optional[str] = None,
              action_dims: int = ACTION_DIMS, phyre_stem: Optional[bool] = None) -> nn.Module:
    """dqn: PHYRE's DQN network (ResNet-18 + FiLM action); preset 'paper'
    (PHYRE's widths, 256 px scenes) or 'cpu' (a quarter of the widths, 64 px).
    Trained from random init, as PHYRE's was: it has no pretrained weights.
    action_dims: 3 (one ball) or 6 (two balls); training sets it from the data.
    phyre_stem: PHYRE's 7 scene channels and conv1 init (``PHYRE_STEM``); None:
    the preset's (paper: on)."""
    if action_dims not in (3, 6):
        raise LfidError(f"dqn takes actions of 3 (one ball) or 6 numbers (two balls), got "
                        f"{action_dims!r}.")
    chosen = resnet18_architecture("dqn", PRESETS, preset, image_size, channels, pretrained)
    stem = PHYRE_STEM.get(preset, False) if phyre_stem is None else bool(phyre_stem)
    network = FilmResNet(action_hidden=action_hidden, action_layers=action_layers,
                         action_dims=action_dims, phyre_stem=stem, **chosen)
    network = with_resolved_config(network, chosen)
    if stem:  # recorded only where on, so the cpu runs' configs stay as they were
        network.resolved_config["phyre_stem"] = True
    return network


# At the cpu recipe it trains in channels-last order: in the real loop 1.23x
# the steps/s and 1.79x the scored candidates/s on 2 cores, the same model to
# float rounding (benchmarks/bench_levers.py, docs/measurements.md).
@register_model("pixel-resnet", schema=PIXEL_SCHEMA,
                train_defaults={"cpu": {"channels_last": True}})
def build_pixel_resnet(preset: str = "cpu", image_size: Optional[int] = None,
                       channels: Optional[tuple] = None,
                       pretrained: Optional[str] = None, stem: Optional[str] = None) -> nn.Module:
    """pixel-resnet: the DQN's ResNet-18 on the first frame with the ball drawn
    in (the action as pixels, LfI); presets as dqn's. stem: "wide" (the
    default, the DQN's) or "deep" (``lfid.models.resnet_trunk``)."""
    chosen = resnet18_architecture("pixel-resnet", PRESETS, preset, image_size, channels,
                                   pretrained)
    stem = stem or "wide"
    return with_resolved_config(PixelResNet(stem=stem, **chosen), chosen, stem)
