"""``python -m deltaftc``: the same command line as ``deltaftc``."""

import sys

from deltaftc.cli import main

sys.exit(main())
