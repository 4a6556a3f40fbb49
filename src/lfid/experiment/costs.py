"""What a plan's stages cost, for the dry run: simulations, renders,
samples and bytes per stage, and CPU-hours at this machine's measured rates.

Estimated from the plan and what the store already holds (statuses that are
cached give exact sample counts; tasks whose samples are stored cost
nothing); upper bounds elsewhere. Training is GPU work and not costed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from lfid.data.codec import PLANNING_RATIO
from lfid.evaluate import NEEDS_FIRST_FRAMES, NEEDS_NOTHING, NEEDS_ROLLOUTS, model_needs
from lfid.experiment.stages import (DATA, EVALUATE, STATUS_CACHE, Stage, samples_root,
                                    status_cache)
from lfid.metrics import MAX_ATTEMPTS


@dataclass(frozen=True)
class Cost:
    """What one stage spends: full simulations (statuses, rollouts), one-step
    first-frame renders, samples written or read, bytes on disk. Upper bounds
    where the statuses are not known yet (a dataset's samples)."""

    simulations: int = 0
    renders: int = 0
    samples: int = 0
    bytes: int = 0


class CostModel:
    """Costs of the stages of one plan; remembers the sample-store tasks it
    has counted, so a task two datasets share is counted once."""

    def __init__(self, store: Path):
        self.store = Path(store)
        self.planned: set = set()

    def cost(self, stage: Stage) -> Optional[Cost]:
        """The stage's cost (None: not costed), as its kind reckons it."""
        return stage.cost(self)

    def status_cache(self, stage: Stage) -> Cost:
        """The missing tasks' simulations, but a shipped task's (lfid.data.shipped):
        those cost the verification sample, once (at most their statuses)."""
        from lfid.data.cache import VERIFY_SAMPLE
        from lfid.data.shipped import shipped_task_ids
        from lfid.tasks import tier_of_setup

        cache = status_cache(stage)
        missing = cache.missing(stage.tasks) if cache is not None else list(stage.tasks)
        actions = stage.config.num_actions
        shipped = shipped_task_ids(actions, tier_of_setup(stage.config.eval_setup))
        simulated = [t for t in missing if t not in shipped]
        checked = min(VERIFY_SAMPLE, (len(missing) - len(simulated)) * actions)
        return Cost(simulations=len(simulated) * actions + checked,
                    bytes=len(missing) * (actions + 128))

    def data(self, stage: Stage) -> Cost:
        from lfid.data.build import CHECKED_SCENE_SAMPLES, choose_actions, sampling_key
        from lfid.data.layout import task_folder

        config = stage.config
        cache = status_cache(stage)  # None: no cache yet
        # Tasks that are in the sample store (or counted already) cost
        # nothing; the rest exactly where the statuses are cached, else at
        # the per-task caps; bytes at the codec's planning ratio.
        store = samples_root(self.store) / sampling_key(config)
        new = [t for t in stage.tasks if (store, t) not in self.planned
               and not (task_folder(store, t) / "meta.json").exists()]
        self.planned.update((store, t) for t in new)
        near = config.near_solved * len(new)  # at most: invalid draws are dropped
        samples = sum(len(choose_actions(cache.statuses(t), config, t))
                      if cache is not None and cache.has(t)
                      else min(config.positives + config.negatives, config.num_actions)
                      for t in new) + near
        # First frames are renders, but a near-solved draw's label is simulated;
        # a scene dataset simulates a few cached labels of each task again.
        checked = CHECKED_SCENE_SAMPLES * len(new) if config.frames == 0 else 0
        return Cost(simulations=samples if config.frames > 1 else near + checked,
                    renders=samples if config.frames == 1 else 0, samples=samples,
                    bytes=samples * config.frames * config.resolution ** 2 // PLANNING_RATIO)

    def evaluation(self, stage: Stage) -> Cost:
        """At most 100 simulated attempts per task, plus what scoring needs: a
        first-frame render or a full rollout of every candidate."""
        count = len(stage.tasks)
        scored = count * stage.config.candidates
        if stage.output is None:
            needs = NEEDS_NOTHING
        else:  # from the run's config alone: it may not be trained yet
            from lfid.models.registry import scoring_input

            config = stage.options.get("train_config")
            needs = model_needs(scoring_input(config.model, config.input), config.num_frames)
        if needs == NEEDS_ROLLOUTS:
            # A rollout per candidate, counted as a full simulation (an upper
            # bound: scoring truncates them to the frames read), and the
            # attempts whose status the truncated rollouts did not tell.
            return Cost(simulations=scored + count * MAX_ATTEMPTS)
        return Cost(simulations=count * MAX_ATTEMPTS,
                    renders=scored if needs == NEEDS_FIRST_FRAMES else 0)


def measure_rates(pool, pairs: int = 256) -> tuple:
    """(status simulations/s, first-frame renders/s) per simulator process of
    this pool, timed on standard actions of one task after a warm-up."""
    from lfid.tasks import standard_actions

    task = ["00000:000"] * pairs
    actions = standard_actions(pairs)
    pool.statuses(task[:8], actions[:8])  # loads the task in every worker
    rates = []
    for run in (lambda: pool.statuses(task, actions), lambda: pool.first_frames(task, actions)):
        started = time.perf_counter()
        run()
        rates.append(pairs / (time.perf_counter() - started) / pool.num_workers)
    return tuple(rates)


def plan_lines(costs: dict, rates: tuple) -> list:
    """A dry run's plan: per stage kind and in total, simulations, renders,
    samples, MiB on disk and CPU-hours at the measured per-core rates.
    costs: {(kind, name): Cost}."""
    simulate_rate, render_rate = rates
    by_stage: dict = {}
    for (stage, _), cost in costs.items():
        total = by_stage.setdefault(stage, [0, 0, 0, 0])
        for i, value in enumerate((cost.simulations, cost.renders, cost.samples, cost.bytes)):
            total[i] += value
    lines = [f"plan: on this machine's measured rates per core, {simulate_rate:.0f} "
             f"simulations/s and {render_rate:.0f} first-frame renders/s; samples are upper bounds "
             f"where the statuses are not cached yet; training is not included (GPU work)",
             f"  {'stage':24} {'simulations':>14} {'renders':>14} {'samples':>12} {'MiB':>9} "
             f"{'CPU-hours':>10}"]
    order = (STATUS_CACHE, DATA, EVALUATE)
    by_stage = dict(sorted(by_stage.items(),
                           key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
    by_stage["total"] = [sum(values) for values in zip(*by_stage.values())]
    for stage, (sims, renders, samples, size) in by_stage.items():
        hours = (sims / simulate_rate + renders / render_rate) / 3600
        lines.append(f"  {stage:24} {sims:>14,} {renders:>14,} {samples:>12,} "
                     f"{size / 2 ** 20:>9.1f} {hours:>10.2f}")
    return lines
