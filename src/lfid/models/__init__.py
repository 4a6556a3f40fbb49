"""Models: one registry (``build_model``) for every family."""

from lfid.models.registry import build_model, list_models, rebuild, register_model
from lfid.models import classifiers, lfd, timesformer  # noqa: E402,F401  (register families)

__all__ = ["build_model", "list_models", "rebuild", "register_model"]
