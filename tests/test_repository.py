"""What the repository tracks stays small (issue 35): no big files, no training checkpoints or replay buffers
outside the shipped pretrained models, and a bounded total. Runs are scratch (``runs/``, ignored); finished
jobs travel between machines outside the repository (docs/development.md, "Moving a long study between
machines")."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parent.parent
MB = 1_000_000

MAX_FILE = 5 * MB
# Shipped with the package: the 30 selected models of `--checkpoint pretrained:...` (about 21 MB).
PRETRAINED = "src/advdrive/data/pretrained/"
# What a run folder holds that must not be committed (advdrive.agents.checkpoint): the model and the
# replay-buffer state (checkpoint/model.safetensors, checkpoint/state.safetensors), the snapshots
# (snapshots/episode-*.safetensors) and the selected model (selected.safetensors); torch and numpy dumps
# in case a tool writes one.
CHECKPOINT_SUFFIXES = (".safetensors", ".pt", ".pth", ".ckpt", ".npz", ".npy", ".pkl")
# Issue 35: "the tracked tree outside data/pretrained/ under a stated total", 40 MB. Measured when results/carried/
# left and the large evaluations.json were gzipped (read as evaluations.json.gz by every reader): 31.6 MB.
MAX_TOTAL = 40 * MB


@pytest.fixture(scope="module")
def tracked() -> dict[str, int]:
    """Every tracked path (the index: what a commit takes) and its size in the work tree."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    try:
        listing = subprocess.run(["git", "ls-files", "-z"], cwd=REPOSITORY, capture_output=True, check=True).stdout
    except subprocess.CalledProcessError:
        pytest.skip(f"{REPOSITORY} is not a git checkout")
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=REPOSITORY, capture_output=True, text=True)
    if top.returncode != 0 or Path(top.stdout.strip()).resolve() != REPOSITORY:
        pytest.skip(f"{REPOSITORY} is not the top of a git checkout")  # e.g. an unpacked sdist inside another repo
    sizes = {}
    for name in listing.decode().split("\0"):
        if name and os.path.lexists(REPOSITORY / name):  # a file deleted but not yet staged has no size
            sizes[name] = os.lstat(REPOSITORY / name).st_size
    return sizes


def _exempt(path: str) -> bool:
    return path.startswith(PRETRAINED)


def test_no_tracked_file_is_over_5_mb(tracked):
    big = {p: f"{s / MB:.1f} MB" for p, s in tracked.items() if s > MAX_FILE}
    assert big == {}, "keep large outputs out of git (runs/ and outputs/ are ignored)"


def test_no_checkpoint_or_replay_buffer_is_tracked_outside_the_pretrained_models(tracked):
    found = sorted(p for p in tracked if p.lower().endswith(CHECKPOINT_SUFFIXES) and not _exempt(p))
    assert found == [], ("a run's checkpoints stay in runs/ (scratch); carry finished jobs outside the repository "
                         "with scripts/carry_runs.py (docs/development.md)")


def test_the_tracked_tree_outside_the_pretrained_models_stays_under_40_mb(tracked):
    total = sum(s for p, s in tracked.items() if not _exempt(p))
    largest = sorted(((s, p) for p, s in tracked.items() if not _exempt(p)), reverse=True)[:5]
    assert total <= MAX_TOTAL, f"{total / MB:.1f} MB tracked; largest: {largest}"


def _pulled_in(name: str, extras: tuple[str, ...]) -> set[str]:
    """The canonical names of every distribution that installing ``name[extras]`` puts in this environment:
    the installed distributions' requirements, walked recursively, with their markers evaluated here."""
    from importlib.metadata import PackageNotFoundError, distribution

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    seen: set[tuple[str, str]] = set()
    found: set[str] = set()
    todo = [(canonicalize_name(name), extra) for extra in ("", *extras)]
    while todo:
        dist_name, extra = todo.pop()
        if (dist_name, extra) in seen:
            continue
        seen.add((dist_name, extra))
        found.add(dist_name)
        try:
            requires = distribution(dist_name).requires or []
        except PackageNotFoundError:
            continue  # named but not installed: still listed, so the pin check names it
        for text in requires:
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate({"extra": extra}):
                continue
            todo += [(canonicalize_name(req.name), e) for e in ("", *sorted(req.extras))]
    return found


def test_constraints_pin_every_distribution_the_projects_own_install_pulls_in():
    """The project's own installs (Makefile, CI: ``pip install -e '.[all,test]' -c constraints.txt``) are the
    same everywhere: every distribution they pull in is pinned with ``==`` in constraints.txt (``make
    constraints`` writes it from .venv), at the version installed here; torch stays the CPU build's 2.13.0."""
    from importlib.metadata import PackageNotFoundError, version

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    try:
        version("advdrive")
    except PackageNotFoundError:
        pytest.skip("advdrive is not installed (its requirements come from its installed metadata)")
    pins = {}
    for line in (REPOSITORY / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            req = Requirement(line)
            specs = list(req.specifier)
            assert len(specs) == 1 and specs[0].operator == "==", f"constraints.txt: {line!r} is not NAME==VERSION"
            pins[canonicalize_name(req.name)] = specs[0].version
    wanted = _pulled_in("advdrive", ("all", "test")) - {"advdrive", "advdrive-lab"}
    assert sorted(wanted - set(pins)) == [], "unpinned: run `make constraints` (docs/development.md)"
    assert pins["torch"] == "2.13.0"
    installed = {}
    for name in sorted(wanted):
        try:
            installed[name] = version(name).split("+")[0]  # torch 2.13.0+cpu is the pin 2.13.0
        except PackageNotFoundError:
            installed[name] = None
    stale = {n: (pins[n], v) for n, v in installed.items() if v != pins[n]}
    assert stale == {}, "constraints.txt (pin, installed) differ: run `make constraints` after an install"
