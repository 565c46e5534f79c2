"""Why a policy collides or breaks the safety zone: every such event of greedy episodes, classified
by cause from the vehicle list at the event, with what the agent saw of the vehicle it met one step
before (lab/notebook/learning.md, "Diagnosis"; ``lab/scripts/collision_causes.py``, ``lab/scripts/failure_strips.py``).

Causes (the vehicle met is the one whose footprint overlaps the ego, or nearest inside the safety zone):

- ``switched into an occupied gap``: the ego was changing lane and the vehicle was alongside (|dy| < lengths);
- ``cut in front of a faster follower``: the ego was changing lane, the vehicle came from behind, faster;
- ``cut in behind a slower leader``: the ego was changing lane, the vehicle ahead, slower;
- ``ran into its leader``: the ego kept its lane, the vehicle ahead in it, slower;
- ``hit from behind``: the ego kept its lane, the vehicle from behind, faster;
- ``adversary cut in``: the vehicle itself was changing lane into the ego's path;
- ``other``.
"""

from __future__ import annotations

from collections import Counter

import gymnasium as gym
import numpy as np

from advdrive.core.config import MPS_TO_KMH, ScenarioConfig
from advdrive.envs.decisions import step_watching
from advdrive.envs.env import ENV_ID
from advdrive.evaluate.evaluation import EpisodeSchedule, Policy
from advdrive.sim import Scene
from advdrive_lab.reading import before_reading

EVENTS = ("collision", "safety")


def met_vehicle(vehicles: dict, i: int, safety_m: float) -> int | None:
    """Index of the vehicle the ego met in env i: overlapping laterally, smallest bumper gap."""
    beside = vehicles["present"][i] & (np.abs(vehicles["dx_m"][i]) < 0.5 * (2.0 + vehicles["width_m"][i]))
    gaps = np.where(beside, vehicles["gap_m"][i], np.inf)
    k = int(np.argmin(gaps))
    return k if gaps[k] < safety_m + 1e-9 else None


def cause(ego_switching: bool, ego_speed_mps: float, v: dict) -> str:
    """The kind of event, from the ego's state and the met vehicle's row (dy, speed, lateral speed, gap)."""
    if v is None:
        return "other"
    cutting_in = v["lateral_speed_mps"] != 0.0 and np.sign(v["lateral_speed_mps"]) == -np.sign(v["dx_m"])
    if cutting_in and not ego_switching:
        return "adversary cut in"
    if ego_switching:
        if v["gap_m"] < 0.0 and abs(v["dy_m"]) < v["length_m"]:
            return "switched into an occupied gap"
        if v["dy_m"] < 0.0 and v["speed_mps"] > ego_speed_mps:
            return "cut in front of a faster follower"
        if v["dy_m"] > 0.0 and v["speed_mps"] < ego_speed_mps:
            return "cut in behind a slower leader"
        return "switched into an occupied gap"
    if v["dy_m"] > 0.0 and v["speed_mps"] <= ego_speed_mps:
        return "ran into its leader"
    if v["dy_m"] < 0.0 and v["speed_mps"] >= ego_speed_mps:
        return "hit from behind"
    return "other"


def classify(policy: Policy, config: ScenarioConfig, episodes: int, seed: int, num_envs: int = 64,
             scene: Scene | None = None) -> dict:
    """Run ``episodes`` greedy episodes, episode i from env seed ``seed + i`` (the first of each env from
    ``scene`` when given; an agent in its own env, as :func:`advdrive.evaluate.evaluation.run_episodes` runs it)
    and classify every collision and safety breaking; returns the outcome counts, the causes as
    shares of episodes, and every event, with the vehicle met as it was one simulator step before."""
    before_reading([policy], episodes, seed, "collision causes")
    env = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", config=config)
    if hasattr(policy, "wrap_env"):
        env = policy.wrap_env(env)
    rng = np.random.default_rng(seed)
    schedule = EpisodeSchedule(1, num_envs, episodes, seed)  # episode i from env seed seed + i
    obs, infos = env.reset(seed=schedule.first_seeds(), options=None if scene is None else {"scene": scene})
    events, outcomes = [], Counter()
    state = {"done": 0, "previous": infos}

    def watch(_obs, rewards, term, trunc, step_infos, counted):
        previous = state["previous"]
        for i in np.nonzero((term | trunc) & counted & schedule.running_any)[0]:
            schedule.finish(int(i))
            state["done"] += 1
            outcome = str(step_infos["outcome"][i])
            outcomes[outcome] += 1
            if outcome in EVENTS:
                events.append(_event(outcome, i, step_infos, previous, config))
        state["previous"] = step_infos

    while state["done"] < episodes:
        obs, _, _, _, infos = step_watching(env, policy(obs, infos, rng), watch)
        schedule.start_next(env.unwrapped)
    env.close()
    done = state["done"]
    table = Counter((e["outcome"], e["cause"]) for e in events)
    return {"episodes": done, "outcomes": dict(outcomes),
            "causes": [{"outcome": o, "cause": c, "count": n, "percent_of_episodes": 100 * n / done}
                       for (o, c), n in table.most_common()],
            "events": events}


def _event(outcome: str, i: int, infos: dict, previous: dict, config: ScenarioConfig) -> dict:
    """One collision or safety breaking of env i: its cause, the vehicle met then and a step before."""
    speed_before = float(previous["speed_kmh"][i]) / MPS_TO_KMH
    k = met_vehicle(infos["vehicles"], i, config.safety_distance_m)
    row = None if k is None else {f: float(infos["vehicles"][f][i][k]) for f in
                                  ("dy_m", "dx_m", "gap_m", "speed_mps", "lateral_speed_mps", "length_m")}
    seen = None if k is None else {f: float(previous["vehicles"][f][i][k]) for f in ("dy_m", "dx_m", "gap_m",
                                                                                  "speed_mps")}
    return {"outcome": outcome, "cause": cause(bool(previous["switching"][i] or infos["switching"][i]), speed_before,
                                               row),
            "vehicle_at_event": row, "vehicle_one_step_before": seen,
            "in_grid_one_step_before": None if seen is None else
            bool(-config.grid_behind_m <= seen["dy_m"] < config.grid_ahead_m
                 and abs(seen["dx_m"]) < (config.grid_lanes / 2) * config.lane_width_m),
            "ego_speed_mps_one_step_before": speed_before, "step": int(infos["step"][i])}


def vehicles_at(trace, t: int, config: ScenarioConfig) -> dict:
    """The vehicle list of a recorded trace's state t (:class:`advdrive.media.Trace`), as a batch of one env."""
    o = {f: trace.others[f][t] for f in trace.others}
    moto = o["motorcycle"].astype(bool)
    v = {"present": o["present"].astype(bool), "dy_m": o["dy_m"], "dx_m": o["dx_m"], "gap_m": o["gap_m"],
         "speed_mps": o["speed_kmh"] / MPS_TO_KMH, "lateral_speed_mps": o["lateral_speed_mps"],
         "length_m": np.where(moto, config.motorcycle_length_m, config.car_length_m),
         "width_m": np.where(moto, config.motorcycle_width_m, config.car_width_m)}
    return {k: np.asarray(a)[None] for k, a in v.items()}


def kind_of(trace, config: ScenarioConfig) -> str:
    """``"collision: ran into its leader"``: the outcome of a trace's episode and its cause."""
    t = len(trace.action) - 1
    vehicles = vehicles_at(trace, t, config)
    k = met_vehicle(vehicles, 0, config.safety_distance_m)
    row = None if k is None else {f: float(a[0][k]) for f, a in vehicles.items()}
    switching = bool(trace.ego["switching"][t] or trace.ego["switching"][max(t - 1, 0)])
    return f"{trace.outcome}: {cause(switching, float(trace.ego['speed_kmh'][max(t - 1, 0)]) / MPS_TO_KMH, row)}"
