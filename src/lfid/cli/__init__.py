"""The ``lfid`` command line: one console script, one subcommand per stage.

Each command's options are a dataclass (``lfid.cli.options``) that tyro
fills from the flags (``lfid.cli.parsing``); they are validated here, at the
boundary: an LfidError is printed as one sentence (no traceback) and exits
with status 2.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from lfid.errors import LfidError
from lfid.paths import default_cache_dir

__all__ = ["main"]


def main(argv: Optional[Sequence[str]] = None) -> int:
    from lfid.cli.parsing import parse

    try:
        command, options = parse(sys.argv[1:] if argv is None else argv)
        command.handler(options)
    except LfidError as error:
        print(f"lfid: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lfid: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except Exception as error:  # a bug, not bad input: one line here, the traceback in a log
        log = _crash_log()
        first = (str(error).strip().splitlines() or [""])[0][:160]
        print(f"lfid: internal error ({type(error).__name__}: {first}); the traceback is in "
              f"{log}; please report it with that file.", file=sys.stderr)
        return 1
    return 0


def _crash_log() -> Path:
    """Write the current exception's traceback to $LFID_HOME/logs (else the
    temporary folder); the file's path."""
    import tempfile
    import traceback

    text = traceback.format_exc()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for folder in (default_cache_dir().parent / "logs", Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"lfid-crash-{stamp}-{os.getpid()}.log"
            path.write_text(text)
            return path
        except OSError:
            continue
    return Path("(no writable folder for the log)")


