"""The real simulator pool, counting the calls that reach it (not a mock:
every call runs on the pool)."""

from __future__ import annotations

import hashlib

import numpy as np


class PoolCalls:
    """``pool`` with each method call recorded in ``keys``: its name and a
    digest of its arguments."""

    def __init__(self, pool):
        self.pool, self.keys = pool, []

    @property
    def calls(self) -> list:
        """The names of the calls, in order."""
        return [name for name, _ in self.keys]

    def __getattr__(self, name):
        method = getattr(self.pool, name)
        if not callable(method):  # num_workers
            return method

        def counted(*args, **kwargs):
            digest = hashlib.sha256(repr(kwargs).encode())
            for arg in args:
                task_ids = isinstance(arg, (list, tuple)) and arg and isinstance(arg[0], str)
                digest.update("\0".join(arg).encode() if task_ids else np.asarray(arg).tobytes())
            self.keys.append((name, digest.hexdigest()))
            return method(*args, **kwargs)
        return counted
