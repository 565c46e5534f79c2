"""What a training run shows and hears while it runs: the progress bar, TensorBoard scalars (when
installed), and Ctrl-C / SIGTERM turned into a clean stop."""

from __future__ import annotations

import signal
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm


class ProgressBar:
    """The progress bar: episodes of all learners, collision rate and reward of the last 50, steps/s, ETA."""

    def __init__(self, learners: Sequence[Any], enabled: bool):  # advdrive.agents.trainer.Learner
        seeds_ = [learner.cfg.seed for learner in learners]
        agent = learners[0].cfg.agent
        label = f"{agent} seed {seeds_[0]}" if len(seeds_) == 1 else f"{agent} x{len(seeds_)} seeds"
        self.bar = tqdm(total=sum(learner.cfg.episodes for learner in learners),
                        initial=sum(len(learner.log) for learner in learners), desc=label, unit="ep",
                        disable=not enabled)
        self.recent: deque = deque((r for learner in learners for r in learner.log[-50:]), maxlen=50 * len(learners))

    def update(self, ended: list[dict[str, Any]], rate: float) -> None:
        self.recent.extend(ended)
        self.bar.update(len(ended))
        if ended and not self.bar.disable:  # the figures only change when an episode ends
            recent = self.recent
            self.bar.set_postfix(collision50=f"{sum(r['outcome'] == 'collision' for r in recent) / len(recent):.0%}",
                                 reward50=f"{np.mean([r['return'] for r in recent]):.2f}",
                                 steps_s=f"{rate:,.0f}", refresh=False)

    def close(self) -> None:
        self.bar.close()


def tensorboard(run_dir: Path, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is an optional extra
        return None
    return SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge_step or None)


def write_scalars(writer, row: dict[str, Any]) -> None:
    for key in ("return", "length", "mean_speed_kmh", "planner_fraction", "epsilon"):
        writer.add_scalar(f"episode/{key}", row[key], row["episode"])
    writer.add_scalar("episode/collision", row["outcome"] == "collision", row["episode"])


class StopRequest:
    """Turns Ctrl-C / SIGTERM into a request to stop at the end of the current step, so the
    checkpoint written on the way out is consistent."""

    def __init__(self):
        self.requested = False

    def _handle(self, signum, frame):
        self.requested = True

    def __enter__(self):
        self._old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for s in self._old:
                signal.signal(s, self._handle)
        except ValueError:  # not the main thread: signals stay as they were
            self._old = {}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False
