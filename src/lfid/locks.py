"""Many drivers, one store: every stage claims its output with a file lock.

Two drivers that share a store (two experiments on one ``$LFID_HOME``, a
cluster's shared file system) may need the same output: a status cache task,
a task's samples, a run, an evaluation. The first to claim it does the work;
the other waits, saying what it waits for and who holds it, and then finds it
done. The locks are ``flock`` locks (the ``filelock`` package), which the
operating system drops when their holder dies, even by SIGKILL: the next
driver then takes over and resumes from what was written.

An output ``P`` is locked through ``P.parent/.locks/P.name.lock``, beside it
rather than in it, so an output that is renamed into place (a task's sample
folder) has its lock before it exists. While a lock is held,
``P.name.owner`` beside the lock says who holds it (pid, host, since when);
it is removed on release (a killed holder's stays, and is overwritten by the
next holder).
"""

from __future__ import annotations

import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Iterator

from filelock import FileLock, Timeout

LOCKS = ".locks"
# How often a waiting driver repeats what it waits for.
REMIND_EVERY_S = 60.0
# The outputs this process holds through ``claim`` (lock path -> depth), so
# that a stage that claims its output and then calls a function that claims
# it again (the runner's train stage, then ``train``) does not wait on itself.
_HELD: dict = {}


def lock_path(output: Path) -> Path:
    """Where the lock of ``output`` (a file or folder, existing or not) lives."""
    output = Path(output)
    return output.parent / LOCKS / f"{output.name}.lock"


def _owner_path(output: Path) -> Path:
    return lock_path(output).with_suffix(".owner")


def holder(output: Path) -> str:
    """Who holds (or last held) the lock of ``output``, in words."""
    try:
        owner = json.loads(_owner_path(output).read_text())
    except (OSError, ValueError):
        return "another process"
    since = time.strftime("%H:%M:%S", time.localtime(owner.get("since", 0)))
    return f"pid {owner.get('pid')} on {owner.get('host')} since {since}"


class Claim:
    """A held lock on one output; ``release()`` (or leaving ``claim``'s
    ``with``) gives it back."""

    def __init__(self, output: Path):
        self.output = Path(output)
        path = lock_path(self.output)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(path), thread_local=False)

    def try_acquire(self) -> bool:
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            return False
        self._mark()
        return True

    def acquire(self, what: str, log: Callable[[str], None]) -> None:
        """Block until the lock is ours, saying what we wait for now and then."""
        if self.try_acquire():
            return
        log(f"  waiting for {what}: held by {holder(self.output)}")
        while True:
            try:
                self._lock.acquire(timeout=REMIND_EVERY_S)
                break
            except Timeout:
                log(f"  still waiting for {what}: held by {holder(self.output)}")
        self._mark()

    def _mark(self) -> None:
        owner = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        path = _owner_path(self.output)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(owner))
        os.replace(tmp, path)

    def release(self) -> None:
        if self._lock.is_locked:
            _owner_path(self.output).unlink(missing_ok=True)
            self._lock.release()


@contextmanager
def claim(output: Path, what: str, done: Callable[[], bool],
          log: Callable[[str], None] = print) -> Iterator[bool]:
    """Hold the lock of ``output`` for the ``with`` block, waiting for it if
    another driver holds it. Yields True where this driver must do the work,
    False where ``done()`` says (once the lock is ours) that it is done."""
    if done():
        yield False
        return
    key = str(lock_path(output))
    if key in _HELD:  # this process holds it already (an outer stage)
        yield not done()
        return
    held = Claim(output)
    held.acquire(what, log)
    _HELD[key] = held
    try:
        yield not done()
    finally:
        del _HELD[key]
        held.release()


def claim_each(items: Iterable, output_of: Callable, done: Callable, what: Callable,
               log: Callable[[str], None] = print, batch: int = 1) -> Iterator[list]:
    """Claim many outputs (a task each) for work in batches of up to
    ``batch``: the free ones first, those another driver holds afterwards (by
    which time they are mostly done), so two drivers on one list split it.

    Yields lists of items whose locks this driver holds until the next
    batch is asked for; an item that ``done(item)`` calls done is skipped.
    output_of(item) -> the output locked; what(item) -> words for a wait.
    """
    held: list = []
    taken_later = []

    def give_back():
        for claim_ in held:
            claim_.release()
        held.clear()

    try:
        pending = [i for i in items if not done(i)]
        ready = []
        for item in pending:
            claim_ = Claim(output_of(item))
            if not claim_.try_acquire():
                taken_later.append(item)
                continue
            if done(item):  # finished between the look and the lock
                claim_.release()
                continue
            held.append(claim_)
            ready.append(item)
            if len(ready) == batch:
                yield ready
                give_back()
                ready = []
        if ready:
            yield ready
            give_back()
        for item in taken_later:
            if done(item):
                continue
            claim_ = Claim(output_of(item))
            claim_.acquire(what(item), log)
            held.append(claim_)
            if done(item):
                give_back()
                continue
            yield [item]
            give_back()
    finally:
        give_back()
