"""The statuses lfid ships: the cpu scale's train + dev tasks x 1,000 actions.

PHYRE distributes its own simulation cache (100k standard actions of every
task, ``phyre.get_default_100k_cache``) so that agents do not simulate what
is known; lfid reads it where it is on disk (``lfid.data.cache``). It cannot
be downloaded here, and the cpu scale needs only a few hundred tasks x 1,000
actions, which take 4 minutes on 2 cores to simulate: a fifth of the demo.
So lfid ships those statuses (``SHIPPED_SELECTIONS``' train + dev tasks, the
folds the cpu miniature runs: 321 tasks), 49 kB.

The file is data, not trusted because it is in the package: its SHA-256 is
pinned below before a byte of it is parsed, its arrays are checked, and a
build verifies a sample of its statuses on the simulator before it writes
any (``lfid.data.cache.build_status_cache``). ``tools/ship_statuses.py``
writes it again from a status cache lfid simulated, and prints the new
SHA-256 to pin.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from lfid.errors import LfidError
from lfid.files import sha256_file
from lfid.phyre_b import actions_sha256, tier_of
from lfid.tasks import BALL, standard_actions

SHIPPED_FILE = Path(__file__).with_name("shipped_statuses_ball_1000.npz")
SHIPPED_SHA256 = "d6c53a320063fb7ef0a288d63f52904e819e8bd82dd18ad7fecd612ca1db9f7c"
# The (eval setup, fold) whose cpu-scale train + dev tasks the file holds:
# what the demo and the cpu miniature (mini32.yaml) run.
SHIPPED_SELECTIONS = (("ball_within_template", 0), ("ball_within_template", 1),
                      ("ball_cross_template", 0))
MAX_BYTES = 8 << 20  # the file is 49 kB; never read a large stranger into memory
TASK_ID = re.compile(r"^\d{5}:\d{3}$")
KEYS = {"task_ids", "statuses", "actions_sha256", "phyre"}


@dataclass(frozen=True)
class ShippedStatuses:
    """Statuses of the first ``num_actions`` standard actions of each task.

    task_ids: sorted ball-tier ids (T,); statuses: int8 (T, N) of -1, 0, 1."""

    task_ids: tuple
    statuses: np.ndarray
    phyre: str

    @property
    def num_actions(self) -> int:
        return self.statuses.shape[1]

    def tasks_for(self, num_actions: int, tier: str) -> frozenset:
        """The tasks whose first ``num_actions`` statuses of ``tier`` this
        holds (none where it holds fewer actions, or another tier)."""
        if tier != BALL or self.num_actions < num_actions:
            return frozenset()
        return frozenset(self.task_ids)

    def rows(self, task_ids: Sequence[str], num_actions: int) -> np.ndarray:
        """int8 (len(task_ids), num_actions): the first num_actions statuses
        of each (every prefix of the standard list is the same list)."""
        index = {t: i for i, t in enumerate(self.task_ids)}
        return self.statuses[[index[t] for t in task_ids], :num_actions]


def shipped_task_ids(num_actions: int, tier: str = BALL) -> frozenset:
    """The tasks whose first ``num_actions`` statuses a build can take from
    the shipped file (none where it is absent); what a plan's cost reckons with."""
    shipped = load_shipped()
    return frozenset() if shipped is None else shipped.tasks_for(num_actions, tier)


def actions_digest(num_actions: int) -> str:
    return actions_sha256(standard_actions(num_actions, tier=BALL))


def load_shipped(path: Path = SHIPPED_FILE, sha256: str = SHIPPED_SHA256
                 ) -> Optional[ShippedStatuses]:
    """The shipped statuses, or None where the file is absent (an install
    without package data). Raises LfidError, one sentence, where it is not
    byte for byte the file whose SHA-256 is pinned, or not what it says."""
    path = Path(path)
    if not path.is_file():
        return None
    if path.stat().st_size > MAX_BYTES:
        raise LfidError(f"The shipped statuses {path} hold {path.stat().st_size:,} bytes, more "
                        f"than such a file can; reinstall lfid.")
    if sha256_file(path) != sha256:
        raise LfidError(f"The shipped statuses {path} are not the file this lfid pinned "
                        f"(SHA-256 differs); reinstall lfid, or simulate them with `lfid cache "
                        f"build --no-shipped`.")
    try:
        with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as arrays:
            if set(arrays.files) != KEYS:
                raise ValueError(f"arrays {sorted(arrays.files)}, not {sorted(KEYS)}")
            loaded = {key: arrays[key] for key in KEYS}
    except (OSError, ValueError, EOFError) as error:
        raise LfidError(f"The shipped statuses {path} are unreadable ({error}).") from None
    return _checked(path, loaded)


def _checked(path: Path, arrays: dict) -> ShippedStatuses:
    task_ids, statuses = arrays["task_ids"], arrays["statuses"]

    def refuse(what: str):
        raise LfidError(f"The shipped statuses {path} are not lfid's: {what}.")

    if task_ids.dtype.kind != "U" or task_ids.ndim != 1:
        refuse(f"task_ids are {task_ids.dtype} {task_ids.shape}, not strings")
    ids = tuple(str(t) for t in task_ids)
    if not all(TASK_ID.match(t) and tier_of(t) == BALL for t in ids):
        refuse("a task id is not one of the ball tier's")
    if list(ids) != sorted(set(ids)):
        refuse("task_ids are not sorted and unique")
    if statuses.dtype != np.int8 or statuses.ndim != 2 or statuses.shape[0] != len(ids) \
            or not 1 <= statuses.shape[1] <= 100_000:
        refuse(f"statuses are {statuses.dtype} {statuses.shape} for {len(ids)} tasks")
    if not np.isin(statuses, (-1, 0, 1)).all():
        refuse("a status is not -1, 0 or 1")
    for key in ("actions_sha256", "phyre"):
        if arrays[key].dtype.kind != "U" or arrays[key].shape != ():
            refuse(f"{key} is not one string")
    if str(arrays["actions_sha256"]) != actions_digest(statuses.shape[1]):
        refuse("they were made with another action list")
    return ShippedStatuses(ids, statuses, str(arrays["phyre"]))


def write_shipped(path: Path, task_ids: Sequence[str], statuses: np.ndarray,
                  phyre_version: str) -> str:
    """Write the file (tools/ship_statuses.py); returns its SHA-256."""
    order = np.argsort(np.asarray(task_ids))
    statuses = np.asarray(statuses, np.int8)[order]
    ids = np.asarray(task_ids)[order]
    with open(path, "wb") as stream:
        np.savez_compressed(stream, task_ids=ids.astype(str), statuses=statuses,
                            actions_sha256=np.asarray(actions_digest(statuses.shape[1])),
                            phyre=np.asarray(phyre_version))
    return sha256_file(path)
