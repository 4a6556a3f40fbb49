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


class _LogBar(tqdm):
    """A bar for logs: ``set_postfix`` (a training loss each step) waits for
    the next timed redraw instead of forcing one."""

    def set_postfix(self, ordered_dict=None, refresh=False, **kwargs):
        super().set_postfix(ordered_dict, refresh=False, **kwargs)


def progress_bar(iterable=None, *, file=None, **kwargs):
    """``tqdm(iterable, **kwargs)``, with timed updates where ``file``
    (default stderr) is not a terminal."""
    stream = file if file is not None else sys.stderr
    interactive = bool(getattr(stream, "isatty", lambda: False)())
    if interactive:
        return tqdm(iterable, file=stream, **kwargs)
    kwargs.setdefault("mininterval", LOG_INTERVAL_S)
    kwargs.setdefault("maxinterval", LOG_INTERVAL_S)
    kwargs.setdefault("ascii", True)
    return _LogBar(iterable, file=stream, **kwargs)
