"""``python -m coefpack.synthetic OUT_DIR``: (re)write the synthetic demo campaign."""

from __future__ import annotations

import argparse
import sys

from .write import CAMPAIGN, generate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coefpack.synthetic",
                                     description="Write the synthetic Nacra 17 demo campaign, byte-identically.")
    parser.add_argument("out_dir", nargs="?", default=f"raw_data/{CAMPAIGN}", help="campaign folder to write")
    parser.add_argument("-q", "--quiet", action="store_true", help="do not list the files written")
    args = parser.parse_args(argv)
    files = generate(args.out_dir)
    if not args.quiet:
        for f in files:
            print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
