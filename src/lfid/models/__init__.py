"""Models: one registry (``build_model``) for every family.

Each family module registers its builders when imported; importing this
package imports them all, then the families of outside packages (the
entry-point group ``lfid.models``: docs/extending.md), so ``build_model``
knows every family wherever it is called from.
"""

from lfid.models.registry import (build_model, check_model_config, list_models, list_prefixes,
                                  load_plugins, rebuild, register_model, register_prefix,
                                  source_of)
from lfid.models.schema import (choice, flag, integer, integers, nested, number,  # noqa: F401
                                weights_source)
from lfid.models import classifiers, dqn, lfd, timesformer, video_cnn  # noqa: E402,F401  (they register)

# The families of outside packages (the entry-point group lfid.models,
# docs/extending.md), after lfid's own, so that theirs cannot take a name first.
load_plugins()

__all__ = ["build_model", "check_model_config", "list_models", "list_prefixes", "load_plugins", "rebuild",
           "register_model", "register_prefix", "source_of", "choice", "flag", "integer",
           "integers", "nested", "number", "weights_source"]
