"""Errors meant for the user: the command line prints their message (one
sentence naming the problem and the fix) without a traceback, and so do the
scripts in benchmarks/ and tools/ (``run_script``)."""

import sys
from pathlib import Path
from typing import Callable, Optional


class LfidError(Exception):
    """A problem the user can fix; the message says how."""


class SimulatorError(LfidError):
    """The simulator service could not do what was asked."""


def run_script(main: Callable[[], Optional[int]]) -> int:
    """A script's entry point (benchmarks/, tools/): its exit status, with an
    LfidError printed as one sentence, no traceback, and status 2, as the
    ``lfid`` command line does."""
    try:
        return main() or 0
    except LfidError as error:
        print(f"{Path(sys.argv[0]).name}: error: {error}", file=sys.stderr)
        return 2
