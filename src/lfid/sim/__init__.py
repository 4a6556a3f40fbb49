"""The simulator service: PHYRE in its own Python 3.9 venv, behind the
``Simulator`` protocol (the local SimulatorPool, or the Ray pool)."""

from lfid.sim.pool import SimulatorPool
from lfid.sim.simulator import FirstFrames, Rollouts, Simulator

__all__ = ["FirstFrames", "Rollouts", "Simulator", "SimulatorPool"]
