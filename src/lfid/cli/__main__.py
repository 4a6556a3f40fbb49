"""``python -m lfid.cli``: the console script ``lfid``."""

import sys

from lfid.cli import main

sys.exit(main())
