"""The simulator service: PHYRE in its own Python 3.9 venv, behind SimulatorPool."""

from lfid.sim.pool import FirstFrames, Rollouts, SimulatorPool

__all__ = ["FirstFrames", "Rollouts", "SimulatorPool"]
