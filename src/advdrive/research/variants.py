"""What issue 19's evaluation-only studies share (`scripts/switch_margin.py`, `scripts/interval_transfer.py`):
trained networks drive the same episodes in several variants (a margin on the own switch, a decision interval),
and each variant is set against one of them, paired over the episodes."""

from __future__ import annotations

import argparse

METRICS = ("collision", "success", "safety")


def add_run_arguments(parser: argparse.ArgumentParser, runs_nargs: str = "+", split_help: str = "") -> None:
    """The runs to drive and the episodes to drive them on, with the output file."""
    parser.add_argument("runs", nargs=runs_nargs, help="training runs of one agent and config, one per seed")
    parser.add_argument("--split", default="selection", choices=("selection", "validation", "test"),
                        help=split_help or "test only for a final table (the runs' test-reads.jsonl records the read)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--out", required=True)


def hits(result, metric: str) -> list[bool]:
    """Per episode of an evaluation result: did it end in ``metric``?"""
    return [o == metric for o in result.per_episode["outcome"]]
