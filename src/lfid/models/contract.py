"""What a model family's models must offer, whoever wrote the family: one
``typing.Protocol`` per input kind, checked on every model ``build_model``
returns, so a family from an outside package that misses a part is refused
in one sentence when it is first built, not deep inside training or scoring.

- image: ``forward(images (B, 3, H, W) float in [0, 1]) -> (B,) logits``;
- clip: ``forward(clips (B, T, 3, H, W) float in [0, 1]) -> (B,) logits``;
- scene: ``forward(batch)`` with ``batch.scenes`` and ``batch.actions`` -> (B,) logits
  (PHYRE's DQN: the initial scene and the action as numbers).

Every model also carries ``image_size`` (the frames' side in pixels, which the
simulator pool renders at). A model with its own losses (a dynamics
predictor, AD) defines ``objective(x, y, progress) -> dict`` as well; the
training loop uses it where it exists.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from lfid.errors import LfidError

INPUT_KINDS = ("image", "clip", "scene")


@runtime_checkable
class LfidModel(Protocol):
    """The parts every input kind shares (their shapes differ by ``input_kind``)."""

    input_kind: str
    image_size: int

    def forward(self, inputs): ...

    def parameters(self): ...

    def state_dict(self): ...


def check_contract(name: str, model) -> None:
    """Refuse a model of family ``name`` that lacks a part of the contract."""
    if not isinstance(model, LfidModel):
        missing = [part for part in ("input_kind", "image_size", "forward", "parameters",
                                     "state_dict") if not hasattr(model, part)]
        raise LfidError(f"Model family {name!r} built a {type(model).__name__} without "
                        f"{', '.join(missing)}; a family's models follow lfid.models.contract "
                        f"(a torch.nn.Module with input_kind and image_size).")
    if model.input_kind not in INPUT_KINDS:
        raise LfidError(f"Model family {name!r} built a model of input_kind "
                        f"{model.input_kind!r:.40}; it must be one of {', '.join(INPUT_KINDS)}.")
    size = model.image_size
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 4096:
        raise LfidError(f"Model family {name!r} built a model whose image_size is {size!r:.40}; "
                        f"it must be the frames' side in pixels.")
