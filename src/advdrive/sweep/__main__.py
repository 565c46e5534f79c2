"""``python -m advdrive.sweep ARGS``: the same as ``advdrive sweep ARGS``."""

from __future__ import annotations

import argparse
import sys

from .cli import register


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m advdrive.sweep")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["sweep", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except ValueError as e:
        print(f"advdrive: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # spawned pool workers import this module as __mp_main__: run nothing then
    sys.exit(main())
