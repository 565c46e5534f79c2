"""Per-episode bookkeeping across Gymnasium's NEXT_STEP autoreset, for any loop over a vector env.

With NEXT_STEP, the step after an env's episode ends resets that env: its action is ignored, its
reward is 0, and it belongs to no episode. :class:`EpisodeBook` keeps each env's running sums of
the current episode and knows which steps are such autoresets; test episodes
(:func:`advdrive.evaluation.run_episodes`), recorded traces (:func:`advdrive.media.rollout.run_traces`)
and training (:class:`advdrive.agents.Trainer`) all count episodes with it.
"""

from __future__ import annotations

import numpy as np

FIELDS = ("starting", "ret", "speed", "length", "planner")


class EpisodeBook:
    """Running sums of each env's current episode: return, speed (for the mean), length in steps and
    steps that asked a planner; ``starting`` marks envs whose next step is their autoreset."""

    def __init__(self, n_envs: int):
        self.starting = np.zeros(n_envs, dtype=bool)
        self.ret, self.speed = np.zeros(n_envs), np.zeros(n_envs)
        self.length, self.planner = np.zeros(n_envs, dtype=np.int64), np.zeros(n_envs, dtype=np.int64)

    def add(self, rewards: np.ndarray, speed_kmh: np.ndarray, asked_planner: np.ndarray | None = None) -> np.ndarray:
        """Count one step of every env; returns ``live``: the envs whose step was part of an episode."""
        live = ~self.starting
        self.ret[live] += rewards[live]
        self.speed[live] += speed_kmh[live]
        self.length[live] += 1
        if asked_planner is not None:
            self.planner[live] += asked_planner[live]
        return live

    def episode(self, i: int) -> dict[str, float]:
        """Env i's episode as it stands (call before :meth:`end_step` when it has just ended)."""
        length = int(self.length[i])
        return {"return": float(self.ret[i]), "length": length, "mean_speed_kmh": float(self.speed[i] / length),
                "planner_fraction": float(self.planner[i] / length)}

    def end_step(self, ended: np.ndarray) -> None:
        """The envs ``ended`` (terminated or truncated this step) start over: their next step is the autoreset."""
        self.starting = np.asarray(ended, dtype=bool).copy()
        for name in FIELDS[1:]:
            getattr(self, name)[self.starting] = 0

    def keep(self, rows: np.ndarray) -> None:
        """Only the envs ``rows`` from now on (a smaller batch)."""
        for name in FIELDS:
            setattr(self, name, getattr(self, name)[rows])
