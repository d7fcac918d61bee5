"""Regenerate the MJCF plant and meshes in models/delta3p2us/ from its params.toml.

python tools/gen_model.py          # write the files
python tools/gen_model.py --check  # exit 1 if the checked-in files are stale
"""

import argparse
import sys

from deltaftc.sim import mjcf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only report stale files")
    args = ap.parse_args()
    if args.check:
        stale = mjcf.stale_files()
        for p in stale:
            print(f"stale: {p}")
        return 1 if stale else 0
    files = mjcf.generate()
    mjcf.write(files)
    for p in sorted(files):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
