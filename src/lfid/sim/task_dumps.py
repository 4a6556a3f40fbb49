"""phyre's compiled tasks for the simulator worker, one template at a time.

Why: phyre 0.2.2 ships its tasks as two lzma dumps (7,137 tasks in
``tasks.bin.lzma``, the ball templates and more; 1,200 in ``tasks01.bin.lzma``,
the two-ball ones), and ``phyre.loader.load_compiled_task_dict()`` deserialises
both whole. That took 3-5 s of CPU in every worker process on the development
machine, paid by every pool start, every restarted worker and so every
``lfid`` command, while one template's 100 tasks deserialise in about 20 ms.

So the first worker that needs a task loads only the dump that holds it (as
phyre's loader does when given task ids) and writes that dump again split by
template: one serialised ``TaskCollection`` per template, in a folder of the
simulator venv named after the dumps' sizes and times (a reinstalled phyre gets
a fresh folder). Later workers read just the template they need. Each file is
written to a temporary name and renamed, so workers that split at once, or one
killed part-way, never leave a half-written template (the next split removes
a dead writer's temporary file); where the folder cannot be written, every
worker loads the dump itself, as before.

Like ``worker.py`` it runs under the simulator venv's Python 3.9: standard
library and phyre only.
"""

import collections
import hashlib
import os
import sys
from pathlib import Path


def split_root(prefix):
    """Where the split folders live in the venv at ``prefix``."""
    return Path(prefix) / "var" / "lfid-phyre-tasks"


SPLIT_ROOT = split_root(sys.prefix)  # this interpreter's venv: the simulator's, in a worker


def template_of(task_id):
    """'00012:345' -> '00012'. The simulator venv cannot import lfid, so this
    mirrors ``lfid.phyre_b.template_of`` for the worker's side."""
    return task_id.split(":")[0]


class TaskDumps(object):
    """Compiled tasks by id, read per template from the split dumps.

    ``phyre`` is the imported module (the worker imports it late, after it has
    protected its stdout); ``split_root`` is where the split folders live.
    """

    def __init__(self, phyre, split_root=SPLIT_ROOT):
        self._phyre = phyre
        self._tasks = {}
        self._read_templates = set()
        # Ids phyre's loader refused: asked again, they fail at once instead
        # of deserialising a whole dump per request.
        self._unknown = set()
        self.folder = Path(split_root) / _dumps_key(Path(phyre.settings.TASK_DIR))

    def get(self, task_id):
        """The ``task_if.Task`` of ``task_id``; KeyError if phyre has none."""
        task = self._tasks.get(task_id)
        if task is None:
            self._load(task_id)
            task = self._tasks.get(task_id)
        if task is None:
            raise KeyError("unknown task id %r" % (task_id,))
        return task

    def _load(self, task_id):
        template = template_of(task_id)
        if template in self._read_templates or task_id in self._unknown:
            return  # read already, and the id is not in it
        blob = _read(self.folder / (template + ".bin"))
        if blob is not None:
            collection = self._phyre.simulator.deserialize(self._collection_type()(), blob)
            self._tasks.update((task.taskId, task) for task in collection.tasks)
            self._read_templates.add(template)
            return
        try:
            dump = self._phyre.loader.load_compiled_task_dict([task_id])
        except (RuntimeError, OSError):  # phyre's "Unknown task ids", or no such dump
            self._unknown.add(task_id)
            return
        self._tasks.update(dump)
        self._read_templates.update(template_of(t) for t in dump)
        self._write_split(dump)

    def _write_split(self, dump):
        by_template = collections.defaultdict(list)
        for task_id in sorted(dump):
            by_template[template_of(task_id)].append(dump[task_id])
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for template, tasks in by_template.items():
                blob = self._phyre.simulator.serialize(self._collection_type()(tasks=tasks))
                final = self.folder / (template + ".bin")
                partial = final.with_name("%s.%d.partial" % (final.name, os.getpid()))
                partial.write_bytes(blob)
                os.replace(str(partial), str(final))
            _remove_abandoned_partials(self.folder)
        except OSError:
            pass  # a read-only venv: each worker keeps loading the dump itself

    def _collection_type(self):
        return sys.modules["phyre.interface.task.ttypes"].TaskCollection


def _remove_abandoned_partials(folder):
    """Delete the temporary files of writers that died before their rename
    (``<template>.bin.<pid>.partial`` whose pid is gone). A live writer's file
    is left alone; one on another host sharing the venv may lose its file, and
    its rename then fails into the read-only path (the dump is loaded)."""
    for path in folder.glob("*.partial"):
        if _writer_is_gone(path):
            try:
                path.unlink()
            except OSError:  # another worker removed it first
                pass


def _writer_is_gone(partial):
    """Whether no process has the pid in ``<name>.<pid>.partial``; a name
    without a pid, or a pid we may not signal, counts as alive."""
    try:
        os.kill(int(partial.name.rsplit(".", 2)[1]), 0)
    except ProcessLookupError:
        return True
    except (ValueError, OSError):
        pass
    return False


def _dumps_key(task_dir):
    """A folder name that changes whenever phyre's dumps do."""
    stats = []
    for path in sorted(task_dir.glob("*.bin.lzma")):
        info = path.stat()
        stats.append("%s:%d:%d" % (path.name, info.st_size, info.st_mtime_ns))
    return hashlib.sha256("\n".join(stats).encode()).hexdigest()[:16]


def _read(path):
    try:
        return path.read_bytes()
    except OSError:
        return None
