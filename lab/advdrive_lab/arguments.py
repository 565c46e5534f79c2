"""The study scripts' command lines (``lab/scripts/*.py``): a parser whose errors are one line, argparse types
that name what is wrong, and :func:`run_script`, which makes a script's refusal or a bad input (a missing or garbled
file, a value out of range) one line, ``SCRIPT: error: ...``, and exit status 2, instead of a traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from advdrive.core.arguments import non_negative_int, positive_int
from advdrive.core.files import check_writable, read_bytes_or_gz

__all__ = ["ScriptParser", "existing_dir", "finite_float", "float_list", "int_list", "non_negative_int",
           "positive_int", "read_json", "run_script", "share"]


class ScriptParser(argparse.ArgumentParser):
    """argparse's parser, whose error is one line (``SCRIPT: error: ...``) rather than the usage and the error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        """Parsed, and an ``--out`` that cannot be written refused now, before any episode is read."""
        parsed, rest = super().parse_known_args(args, namespace)
        out = getattr(parsed, "out", None)
        if isinstance(out, (str, Path)):
            try:
                check_writable(out, directory=Path(out).is_dir())
            except ValueError as err:
                self.error(str(err))
        return parsed, rest


def run_script(main: Callable[[], Any]) -> None:
    """Run a script's ``main``: a refusal (``raise SystemExit("what is wrong")``) and the errors of bad input
    (``ValueError``, ``OSError``: a missing or unreadable file, a garbled one, a value out of range) are one line
    and exit status 2. An int that ``main`` returns is the exit status."""
    prog = Path(sys.argv[0]).name
    try:
        code = main()
    except SystemExit as stop:
        if isinstance(stop.code, str):
            _refuse(prog, stop.code)
        raise
    except (ValueError, OSError) as err:
        _refuse(prog, str(err) or type(err).__name__)
    if code:
        sys.exit(code)


def _refuse(prog: str, message: str) -> None:
    print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr)
    sys.exit(2)


def read_json(path: str | Path) -> Any:
    """A JSON file's contents (or of ``path.gz``, where the repository keeps it gzipped); one that is not JSON is
    a ``ValueError`` naming it."""
    try:
        return json.loads(read_bytes_or_gz(path).decode())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not a JSON file ({err})") from None


def existing_dir(text: str) -> Path:
    """An argparse type: a folder that exists."""
    if not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"no folder {text}")
    return Path(text)


def finite_float(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def share(text: str) -> float:
    """An argparse type: a number in [0, 1] (a probability, a share)."""
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def float_list(item: Callable[[str], float] = finite_float) -> Callable[[str], list[float]]:
    """An argparse type: comma-separated numbers, each parsed by ``item``."""
    def parse(text: str) -> list[float]:
        return [item(part.strip()) for part in text.split(",")]

    parse.__name__ = "comma-separated list"
    return parse


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated positive integers (decision intervals: simulator steps >= 1)."""
    return float_list(positive_int)(text)
