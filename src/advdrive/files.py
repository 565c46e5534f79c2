"""Writing result files atomically: write beside the target, then rename over it, so a crash
never leaves half a file (results, logs, configs, figures)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_text_atomic(path: str | Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as f:
        f.write(text)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; results are for sharing
    os.replace(tmp, path)


def save_figure_atomic(fig, path: str | Path, dpi: float = 120) -> None:
    """``fig.savefig`` through a temporary file of the same format, then close the figure."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
