"""Outside packages' plugins, found through an entry-point group
(``importlib.metadata``), as pytest and napari find theirs: the one loader
behind ``lfid.models`` (model families) and ``lfid.scorers`` (agents).

A plugin's module registers what it brings when it is imported; while it
loads, ``source`` names its package, so that each registry records where a
name came from. A plugin that fails to load is reported in one line and
left out, so one broken package does not stop lfid.
"""

from __future__ import annotations

import sys
from typing import Optional


class PluginLoader:
    """The entry points of one group, each imported once.

    what: the kind of plugin, in a warning ("model plugin"); lost: what a
    failed one takes with it ("its families are not registered")."""

    def __init__(self, group: str, what: str, lost: str):
        self.group, self.what, self.lost = group, what, lost
        self.loading: Optional[str] = None  # the package whose entry point is loading
        self.loaded = False

    @property
    def source(self) -> str:
        """Where a name registered now comes from: "lfid", or a package and its entry point."""
        return self.loading or "lfid"

    def load(self, log=None) -> list:
        """Import every entry point of the group (once); [(name, error)] of
        those that failed, each reported in one line on ``log`` (stderr)."""
        from importlib.metadata import entry_points

        if self.loaded:
            return []
        self.loaded = True
        failed = []
        for point in entry_points(group=self.group):
            dist = getattr(point, "dist", None)
            self.loading = (f"{dist.name} {dist.version}" if dist is not None else "a package") \
                + f" (entry point {point.name})"
            try:
                point.load()
            except Exception as error:  # an outside package's bug: say so, keep lfid usable
                first = (str(error).strip().splitlines() or [type(error).__name__])[0][:160]
                failed.append((point.name, first))
                print(f"lfid: warning: the {self.what} {point.name!r} ({point.value}) failed to "
                      f"load ({type(error).__name__}: {first}); {self.lost}.",
                      file=log or sys.stderr)
            finally:
                self.loading = None
        return failed
