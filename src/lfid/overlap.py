"""Overlap of loading and compute: the next item loads in a background
thread while the caller works on the current one."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor


def prefetched(loads):
    """Yield ``load()`` for each of ``loads`` in order, the next one already
    running in a background thread while the caller uses the current one
    (numpy, torch and the simulator pool's pipe reads release the GIL)."""
    loads = iter(loads)
    first = next(loads, None)
    if first is None:
        return
    with ThreadPoolExecutor(max_workers=1) as executor:
        pending = executor.submit(first)
        for load in loads:
            ready = pending.result()
            pending = executor.submit(load)
            yield ready
        yield pending.result()
