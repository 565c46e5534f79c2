"""Checkpoint selection: of a run's snapshots (``DQNConfig.snapshot_every``) and its final weights,
keep the one that drives best on the **selection seeds**, never on the test seeds.

A DQN's greedy policy moves a lot between nearby checkpoints (docs/learning.md), so the last
weights are one draw among many; picking among snapshots on held-out episodes is the usual
remedy (Mnih et al. 2015 kept the best evaluated network). The score is success % minus
collision %, each on ``select_episodes`` episodes; ties go to the later snapshot. The chosen
weights are copied to ``RUN_DIR/selected.safetensors``, which ``evaluate --checkpoint RUN_DIR``,
``reproduce`` and ``sweep`` then use; ``RUN_DIR/selection.json`` holds every candidate's figures.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from . import seeds
from .agents import DQNConfig, GreedyAgent, checkpoint, train_seeds
from .agents.runs import check_runs
from .evaluation import run_episodes
from .files import write_file_atomic, write_text_atomic
from .locks import folder_lock, folder_locks


def selection_seed(cfg: DQNConfig) -> int:
    """The first env seed of the run's selection episodes (:mod:`advdrive.seeds`)."""
    return seeds.block_seed("selection", cfg.seed)


def candidates(run_dir: Path, cfg: DQNConfig) -> list[tuple[int, Path]]:
    """The snapshots, and the final weights when no snapshot was taken at the last episode."""
    found = checkpoint.snapshots(run_dir)
    if not found or found[-1][0] != cfg.episodes:
        found.append((cfg.episodes, checkpoint.resolve_model_file(run_dir / "checkpoint")))
    return found


def select_checkpoint(run_dir: str | Path, cfg: DQNConfig) -> dict[str, Any]:
    """Score every candidate of a finished run on the selection seeds and keep the best. Resumes: a
    selection that is whole (``selection.json`` of this run, ``selected.safetensors`` the very
    candidate it names) is left as it is; a garbled, truncated or foreign one is made again."""
    run_dir = Path(run_dir)
    with folder_lock(run_dir, "run folder"):
        done = finished_selection(run_dir, cfg)
        return done if done is not None else _select(run_dir, cfg)


def finished_selection(run_dir: Path, cfg: DQNConfig) -> dict[str, Any] | None:
    """The run's selection if it is whole, else None."""
    selected = run_dir / checkpoint.SELECTED_FILE
    try:
        summary = json.loads((run_dir / checkpoint.SELECTION_FILE).read_text())
        chosen = run_dir / summary["selected"]["file"]
        whole = (summary["seed"] == selection_seed(cfg) and summary["episodes_each"] == cfg.select_episodes
                 and selected.read_bytes() == chosen.read_bytes())
        _, config, _ = checkpoint.read_model(selected)
    except (OSError, ValueError, KeyError, TypeError):  # missing, garbled, truncated, not ours
        return None
    return summary if whole and not checkpoint.config_diff(config, cfg.to_dict()) else None


def _select(run_dir: Path, cfg: DQNConfig) -> dict[str, Any]:
    rows = []
    for episodes, path in candidates(run_dir, cfg):
        agent = GreedyAgent.from_checkpoint(path, expect_agent=cfg.agent)
        if checkpoint.config_diff(agent.cfg.to_dict(), cfg.to_dict()):
            raise checkpoint.CheckpointError(f"{path} was written by another run than {run_dir}'s; remove it and "
                                             "rerun the training command")
        result = run_episodes(agent, cfg.select_episodes, seed=selection_seed(cfg),
                              num_envs=min(seeds.MAX_BLOCK_ENVS, cfg.select_episodes), config=cfg.scenario,
                              policy_name=cfg.agent, progress=False)
        collision, success = (100 * result.rates[k].rate for k in ("collision", "success"))
        rows.append({"episodes": episodes, "file": str(path.relative_to(run_dir)), "collision_pct": collision,
                     "success_pct": success, "score": success - collision})
    best = max(rows, key=lambda r: (r["score"], r["episodes"]))
    write_file_atomic(run_dir / checkpoint.SELECTED_FILE, lambda tmp: shutil.copyfile(run_dir / best["file"], tmp))
    summary = {"selected": best, "candidates": rows, "seed": selection_seed(cfg),
               "episodes_each": cfg.select_episodes, "score": "success % - collision %"}
    write_text_atomic(run_dir / checkpoint.SELECTION_FILE, json.dumps(summary, indent=2))  # last: marks it done
    return summary


def train_and_select(cfgs: Sequence[DQNConfig], run_dirs: Sequence[str | Path], *, progress: bool = True,
                     on_progress: Callable[[dict[str, float]], None] | None = None) -> list[list[dict[str, Any]]]:
    """:func:`advdrive.agents.train_seeds`, then checkpoint selection for runs that take snapshots, all
    under the run folders' locks."""
    with folder_locks(check_runs(cfgs, run_dirs)):  # refused before the locks create anything
        logs = train_seeds(cfgs, run_dirs, progress=progress, on_progress=on_progress)
        for cfg, run_dir in zip(cfgs, run_dirs, strict=True):
            if cfg.snapshot_every:
                select_checkpoint(run_dir, cfg)
    return logs
