"""Progress bars: live on a terminal, timed updates into a log."""

from __future__ import annotations

import io
import time

from lfid.progress import progress_bar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _redraws(stream, steps: int = 100) -> int:
    with progress_bar(total=steps, file=stream, desc="work") as bar:
        for step in range(steps):
            time.sleep(0.01)  # 1 s in all: a live bar redraws about every 0.1 s
            bar.update()
            bar.set_postfix(loss=f"{1 / (step + 1):.4f}")  # as training does every step
    return stream.getvalue().count("\r")


def test_a_log_gets_a_few_timed_updates_and_a_terminal_a_live_bar():
    log, terminal = io.StringIO(), Terminal()
    in_log, on_terminal = _redraws(log), _redraws(terminal)
    assert in_log <= 3, log.getvalue()  # the start and the end
    assert on_terminal >= 5
    assert "100/100" in log.getvalue()  # the end is always written
