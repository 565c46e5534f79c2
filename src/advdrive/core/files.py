"""Writing result files atomically: write beside the target, then rename over it, so a crash
never leaves half a file (results, logs, configs, figures). Each write has a temporary file of its own
(``.<name>.<random>.tmp*``, the pattern a rerun removes:
:func:`advdrive.agents.checkpoint.remove_partial_checkpoints`)."""

from __future__ import annotations

import gzip
import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def write_text_atomic(path: str | Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; results are for sharing
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)  # a failed write leaves nothing behind
        raise


def read_bytes_or_gz(path: str | Path) -> bytes:
    """The bytes of ``path``, or where only ``path.gz`` is there its uncompressed content: the repository keeps
    its large result summaries gzipped (``evaluations.json.gz``), and whatever reads a summary takes either.
    FileNotFoundError (for ``path``) where neither is there; a garbled ``.gz`` is an OSError naming it."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        packed = path.with_name(path.name + ".gz")
        if not packed.is_file():
            raise
    try:
        return gzip.decompress(packed.read_bytes())
    except (gzip.BadGzipFile, EOFError) as err:  # EOFError: a .gz cut short
        raise OSError(0, f"{packed} is not a whole gzip file ({err or 'cut short'})") from None


def check_writable(path: str | Path, *, directory: bool = False, option: str = "--out") -> None:
    """Before any work: ``path`` can be written, as a file (or, with ``directory``, as a folder to
    write into). Names what is wrong: a folder where a file goes, a file in the way of a folder, a
    folder that cannot be written."""
    path = Path(path)
    if path.exists() and path.is_dir() != directory:
        kind = "a folder" if path.is_dir() else "a file"
        raise ValueError(f"{option} {path}: {kind} is already there, where a {'folder' if directory else 'file'} "
                         "would be written")
    existing = path if directory and path.is_dir() else path.parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{option} {path}: {existing} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".advdrive-write-check-")
    except OSError as err:
        raise ValueError(f"{option} {path}: cannot write in {existing} ({err.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def write_file_atomic(path: str | Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` into a temporary file beside ``path`` (``.<name>.<random>.tmp<suffix>``: the same
    suffix, for writers that read the format from it, and a name of its own, so two writers of one file
    never share one), then rename it over ``path``; a failed write leaves nothing behind. ``tmp`` exists,
    empty, when ``write`` is called."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; results are for sharing
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_figure_atomic(fig, path: str | Path, dpi: float = 120, **savefig) -> None:
    """``fig.savefig`` through a temporary file of the same format, then close the figure."""
    import matplotlib.pyplot as plt

    try:
        write_file_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, **savefig))
    finally:
        plt.close(fig)
