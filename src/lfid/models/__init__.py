"""Models: one registry (``build_model``) for every family."""

from lfid.models.registry import build_model, list_models, rebuild, register_model
from lfid.models import classifiers  # noqa: E402,F401  (registers vit, swin, beit)

__all__ = ["build_model", "list_models", "rebuild", "register_model"]
