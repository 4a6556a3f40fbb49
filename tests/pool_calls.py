"""The real simulator pool, counting the calls that reach it (not a mock:
every call runs on the pool)."""

from __future__ import annotations

import hashlib

import numpy as np


class PoolCalls:
    """``pool`` with each method call recorded in ``calls`` (its name) and
    ``keys`` (its name and a digest of its arguments)."""

    def __init__(self, pool):
        self.pool, self.calls, self.keys = pool, [], []

    def __getattr__(self, name):
        method = getattr(self.pool, name)
        if not callable(method):  # num_workers
            return method

        def counted(*args, **kwargs):
            digest = hashlib.sha256(repr(kwargs).encode())
            for arg in args:
                digest.update(np.asarray(arg).tobytes() if not isinstance(arg, (list, tuple))
                              or not arg or not isinstance(arg[0], str) else
                              "\0".join(arg).encode())
            self.calls.append(name)
            self.keys.append((name, digest.hexdigest()))
            return method(*args, **kwargs)
        return counted
