"""The sample store's layout on disk, read by its writer (``lfid.data.build``)
and its reader (``lfid.data.dataset``) alike.

Layout::

    <samples>/<sampling key>/       one per sampling config (``build.sampling_key``)
        config.json                 the sampling config
        .locks/                     a builder's claim on each task (``lfid.locks``)
        00000-001/                  one folder per task, renamed into place when complete
            reference.bin           the codec's reference frame, uint8 (R, R), compressed
            frames.bin              each sample's frames, compressed on its own
            offsets.npy             int64 (S + 1,): sample i is frames.bin[o[i]:o[i + 1]]
            labels.npy              uint8 (S,), 1 = solved
            actions.npy             float32 (S, 3)
            action_index.npy        int32 (S,), index in the standard action list
            meta.json               counts, bytes and the sha256 of every file above

    <dataset>/                      what ``build_dataset`` is pointed at
        config.json                 the DataConfig it was built with
        manifest.json               written last: the store, tasks, counts, each task's meta hash
"""

from __future__ import annotations

from pathlib import Path

FORMAT = 2
TASK_FILES = ("reference.bin", "frames.bin", "offsets.npy", "labels.npy", "actions.npy",
              "action_index.npy")


def task_folder(store: Path, task_id: str) -> Path:
    return Path(store) / task_id.replace(":", "-")
