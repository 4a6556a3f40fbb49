"""Both simulator backends implement the ``Simulator`` protocol that every
stage takes, so no stage asks which one it has."""

from __future__ import annotations

import inspect

from lfid.sim.pool import SimulatorPool
from lfid.sim.ray_pool import RaySimulatorPool
from lfid.sim.simulator import Simulator

METHODS = sorted(name for name, member in vars(Simulator).items()
                 if inspect.isfunction(member) and not name.startswith("_"))


def test_the_protocol_names_the_calls_stages_make():
    assert {"statuses", "first_frames", "rollouts", "initial_scenes", "release",
            "close", "versions"} <= set(METHODS)


def test_both_pools_have_every_call_with_its_parameters():
    for backend in (SimulatorPool, RaySimulatorPool):
        for name in METHODS:
            ours = getattr(backend, name, None)
            assert callable(ours), f"{backend.__name__} lacks {name}"
            wanted = list(inspect.signature(getattr(Simulator, name)).parameters)
            got = list(inspect.signature(ours).parameters)
            assert got[:len(wanted)] == wanted, (backend.__name__, name, got)


def test_a_live_pool_is_a_simulator(pool):
    assert isinstance(pool, Simulator) and pool.num_workers == 2
    pool.release()  # the local pool has nothing to give back; it keeps working
    assert pool.statuses(["00000:000"], [[0.5, 0.5, 0.5]]).shape == (1,)
