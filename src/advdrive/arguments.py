"""argparse types shared by every sub-command: each names what is wrong and what is allowed."""

from __future__ import annotations

import argparse


def _int_at_least(text: str, low: int, kind: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a {kind} integer, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be a {kind} integer, got {text}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "positive")


def non_negative_int(text: str) -> int:
    return _int_at_least(text, 0, "non-negative")


def seed_list(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7"`` -> [0, 3, 7]; ranges and lists mix (``"0-2,5"``)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        low, dash, high = part.partition("-")
        try:
            values = list(range(int(low), int(high) + 1)) if dash else [int(part)]
        except ValueError:
            raise argparse.ArgumentTypeError(f"seeds are non-negative integers like 0-4 or 0,3,7, got {text!r}") \
                from None
        if dash and int(high) < int(low):
            raise argparse.ArgumentTypeError(f"seed range {part!r} is reversed; write {high}-{low}")
        seeds += values
    if not seeds:
        raise argparse.ArgumentTypeError("the seed list is empty")
    duplicated = sorted({s for s in seeds if seeds.count(s) > 1})
    if duplicated:
        raise argparse.ArgumentTypeError(f"seed(s) {duplicated} appear more than once in {text!r}")
    return seeds
