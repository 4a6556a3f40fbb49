"""Progress bars that suit where the output goes.

On a terminal, tqdm's usual live bar. Into a file or a pipe (a cluster job's
log, CI), a redraw every 0.1 s would write thousands of segments into the log
over a long stage, so the bar redraws at most every ``LOG_INTERVAL_S``
seconds there (and once at the end), in plain ASCII.
"""

from __future__ import annotations

import sys

from tqdm.auto import tqdm

LOG_INTERVAL_S = 30.0


def progress_bar(iterable=None, *, file=None, **kwargs):
    """``tqdm(iterable, **kwargs)``, with timed updates where ``file``
    (default stderr) is not a terminal."""
    stream = file if file is not None else sys.stderr
    interactive = bool(getattr(stream, "isatty", lambda: False)())
    if not interactive:
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S)
        kwargs.setdefault("ascii", True)
    return tqdm(iterable, file=stream, **kwargs)
