"""Ctrl-C (SIGINT) and SIGTERM as a flag that long work checks at safe points.

A KeyboardInterrupt raised wherever the signal lands can land inside a
finaliser (``__del__``), where Python reports and drops it, and the work goes
on to the end as if nothing was pressed. Training and evaluation instead
set a flag here and look at it where stopping loses nothing: training saves
its checkpoint at the next step, an evaluation raises ``KeyboardInterrupt``
itself between two chunks, its finished tasks kept in its progress file.
"""

from __future__ import annotations

import signal


class StopRequest:
    """While entered (in the main thread), SIGINT and SIGTERM set
    ``requested`` instead of raising; the previous handlers come back on
    exit. Elsewhere than the main thread it installs nothing."""

    def __init__(self):
        self.requested = False
        self._previous = {}

    def __enter__(self) -> "StopRequest":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: no handlers
                pass
        return self

    def _handle(self, signum, frame) -> None:
        self.requested = True

    def check(self) -> None:
        """Raise KeyboardInterrupt here, at a safe point, if a stop was asked for."""
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def signal_when_parent_dies(sig: int = signal.SIGTERM) -> None:
    """Ask Linux to send ``sig`` to this process when its parent dies, so that
    a killed driver leaves no worker behind (SIGTERM: a training saves its
    checkpoint first, see ``StopRequest``). A no-op elsewhere. The simulator
    worker keeps its own copy: it runs in the simulator's venv, on the
    standard library alone."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, sig)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
