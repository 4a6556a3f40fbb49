"""Scorers (agents) by name: lfid's baselines and those of outside packages.

A scorer that nothing trains (an agent: RAND, MEM, or one of your own) is
registered under a name with ``register_scorer``; ``lfid evaluate --scorer
NAME`` and an experiment cell's ``scorer: NAME`` build it through
``build_scorer`` from a ``ScorerContext``. An outside package registers its
own through the entry-point group ``lfid.scorers`` (its module calls
``register_scorer`` when imported), as ``lfid.models`` finds model families.

A scorer that learns from the training tasks (``learns_from_statuses``, as
MEM) is given their statuses from the status cache, which the experiment
plan builds for it; one that learns online (``online``) takes a number per
setup from the cell's ``online`` and must have ``observe`` (``lfid.online``).
A scorer of trained models is a run, not a name: ``lfid.scoring``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Optional

import numpy as np

from lfid.errors import LfidError
from lfid.evaluate import MemorizeScorer, RandomScorer, ShuffledRandomScorer
from lfid.plugins import PluginLoader

PLUGIN_GROUP = "lfid.scorers"


@dataclass(frozen=True)
class ScorerContext:
    """What a scorer is built from.

    eval_setup, fold, test_tasks: the tasks it will rank; candidates: K, the
    first K standard actions of each. seed: a seeded scorer's seed. online:
    the cell's (or ``--online``) value for an online scorer, else None.
    train_tasks, train_statuses: for a scorer that learns from statuses, the
    training tasks and their int8 (len(train_tasks), K) statuses (1 solved,
    -1 not, 0 invalid); source: where those came from, for its describe().
    """

    eval_setup: str
    fold: int
    test_tasks: tuple
    candidates: int
    seed: int = 0
    online: Optional[float] = None
    train_tasks: tuple = ()
    train_statuses: Optional[np.ndarray] = None
    source: dict = field(default_factory=dict)


def with_statuses(context: ScorerContext, cache, train_tasks, learned_from: str) -> ScorerContext:
    """``context`` with the statuses of ``train_tasks`` from a
    ``lfid.data.cache.StatusCache`` (its K actions are the candidates)."""
    return replace(context, train_tasks=tuple(train_tasks),
                   train_statuses=cache.matrix(list(train_tasks)),
                   source={"status_cache": str(cache.folder), "learned_from": learned_from})


@dataclass(frozen=True)
class ScorerEntry:
    """A registered scorer: its factory and what it needs."""

    name: str
    factory: Callable[[ScorerContext], object]
    learns_from_statuses: bool = False
    online: bool = False
    seeded: bool = False
    source: str = "lfid"
    summary: str = ""


_SCORERS: dict = {}
# Outside packages' scorers: where the ones registering now come from.
_PLUGINS = PluginLoader(PLUGIN_GROUP, "scorer plugin", "its scorers are not registered")


def register_scorer(name: str, learns_from_statuses: bool = False, online: bool = False,
                    seeded: bool = False):
    """Decorator: register ``factory(context) -> Scorer`` under ``name``.

    learns_from_statuses: it is given the training tasks' statuses; online:
    it takes an online value and learns during evaluation (``observe``);
    seeded: its ``context.seed`` changes its order (a cell's ``seeds``).
    """
    if not isinstance(name, str) or not name or not name.replace("-", "").isalnum():
        raise LfidError(f"A scorer name is letters, digits and dashes, got {name!r}.")

    def decorate(factory):
        if name in _SCORERS:
            raise LfidError(f"A scorer called {name!r} is registered already "
                            f"(from {_SCORERS[name].source}).")
        doc = (factory.__doc__ or "").strip().splitlines()
        _SCORERS[name] = ScorerEntry(name, factory, learns_from_statuses, online, seeded,
                                     _PLUGINS.source, doc[0] if doc else "")
        return factory

    return decorate


def load_scorer_plugins(log=None) -> list:
    """Import every entry point of ``lfid.scorers`` once; [(name, error)] of
    those that failed, each reported in one line and left out."""
    return _PLUGINS.load(log)


def scorer_entry(name: str) -> ScorerEntry:
    """The registered scorer ``name`` (outside packages' included)."""
    load_scorer_plugins()
    if name not in _SCORERS:
        raise LfidError(f"No scorer called {name!r}; the scorers are {', '.join(scorer_names())} "
                        f"(`lfid scorers` lists them with their sources).")
    return _SCORERS[name]


def scorer_names() -> tuple:
    load_scorer_plugins()
    return tuple(_SCORERS)


def build_scorer(name: str, context: ScorerContext):
    """The scorer ``name`` for ``context``, checked against what it declared."""
    entry = scorer_entry(name)
    if context.online is not None and not entry.online:
        raise LfidError(f"The scorer {name!r} does not learn online; drop --online (or the "
                        f"cell's online).")
    if entry.learns_from_statuses and context.train_statuses is None:
        raise LfidError(f"The scorer {name!r} learns from the training tasks' statuses, and "
                        f"none were given.")
    scorer = entry.factory(context)
    if context.online is not None and not callable(getattr(scorer, "observe", None)):
        raise LfidError(f"The scorer {name!r} registered as online but has no observe().")
    return scorer


@register_scorer("random")
def _random(context: ScorerContext):
    """PHYRE's RAND as PHYRE ran it: the standard order for every task, no seed."""
    return RandomScorer()


@register_scorer("random-shuffled", seeded=True)
def _shuffled(context: ScorerContext):
    """A fresh random order per task, seeded per (seed, task)."""
    return ShuffledRandomScorer(seed=context.seed)


@register_scorer("mem", learns_from_statuses=True, online=True)
def _memorize(context: ScorerContext):
    """PHYRE's MEM (its MemoizeAgent); with an online weight, MEM-O."""
    return MemorizeScorer.from_statuses(context.train_tasks, context.train_statuses,
                                        context.test_tasks, source=context.source,
                                        test_simulation_weight=context.online or 0.0)
