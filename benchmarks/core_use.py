"""How busy a run kept the machine's cores, phase by phase.

Reads two files written beside a run (``make demo``, ``lfid experiment``):
SAMPLES, the first line of /proc/stat prefixed with the epoch second, every
few seconds, and LOG, the run's output with each line prefixed the same way:

    ( while sleep 5; do echo "$(date +%s) $(head -1 /proc/stat)"; done ) > SAMPLES &
    make demo 2>&1 | while IFS= read -r l; do echo "$(date +%s) $l"; done > LOG

A phase is a run of consecutive stage lines of one kind (lfid's "  build the
status cache: ...", "  build data: ...", "  train on processes: ...", "  done in
a process ...", "  evaluate: ...", "  draw heat maps: ..."; a training's lines
are one kind, an evaluation's and a heat map's another); what comes before
the first is set-up. For each phase it prints its seconds and the share of
all cores that were not idle (/proc/stat's user to steal over every field
but idle and iowait), between the samples that bound it.

    python benchmarks/core_use.py SAMPLES LOG
"""

from __future__ import annotations

import argparse
import re

KINDS = (("build the status cache", "status cache"), ("build data", "datasets"),
         ("train on processes", "training"), ("done in a process", "training"),
         ("train:", "training"), ("evaluate:", "evaluation"), ("draw heat maps", "evaluation"))


def read_samples(path: str) -> list:
    """[(epoch second, idle jiffies, total jiffies)], in order."""
    out = []
    for line in open(path):
        fields = line.split()
        if len(fields) < 6 or fields[1] != "cpu":
            continue
        values = [int(v) for v in fields[2:10]]
        out.append((int(fields[0]), values[3] + values[4], sum(values)))
    return out


def phases(path: str) -> list:
    """[(name, start second, end second)] from the stage lines of a log."""
    marks, first = [], None
    for line in open(path, errors="replace"):
        stamp, _, text = line.rstrip("\n").partition(" ")
        if not stamp.isdigit():
            continue
        first = first if first is not None else int(stamp)
        kind = next((name for key, name in KINDS if re.match(rf"\s+{re.escape(key)}", text)), None)
        if kind and (not marks or marks[-1][0] != kind):
            marks.append((kind, int(stamp)))
        last = int(stamp)
    if first is None:
        raise SystemExit(f"{path} has no time-stamped line.")
    starts = [("set-up", first)] + marks
    ends = [start for _, start in marks] + [last]
    return [(name, start, end) for (name, start), end in zip(starts, ends)]


def busy_share(samples: list, start: int, end: int) -> float:
    """Share of the cores not idle between the samples nearest inside [start, end]."""
    inside = [s for s in samples if start <= s[0] <= end]
    if len(inside) < 2:
        return float("nan")
    idle = inside[-1][1] - inside[0][1]
    total = inside[-1][2] - inside[0][2]
    return 1.0 - idle / total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples")
    parser.add_argument("log")
    args = parser.parse_args()
    samples = read_samples(args.samples)
    print("| phase | seconds | cores busy |\n|---|---|---|")
    for name, start, end in phases(args.log):
        share = busy_share(samples, start, end)
        print(f"| {name} | {end - start} | "
              f"{'under two samples' if share != share else f'{100 * share:.1f} %'} |")


if __name__ == "__main__":
    main()
