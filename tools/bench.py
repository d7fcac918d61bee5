"""Benchmark the closed loop against the bare MuJoCo step (same as `deltaftc bench`).

python tools/bench.py [--json FILE] [--quick]
"""

import sys

from deltaftc.cli.bench import main

if __name__ == "__main__":
    sys.exit(main())
