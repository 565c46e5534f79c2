"""Why a policy collides or breaks the safety zone (issue 11, diagnosis): every such event of greedy
episodes, classified by cause from the vehicle list at the event, with what the agent saw of the
vehicle it met one decision before.

    .venv/bin/python scripts/collision_causes.py --policy p1 --episodes 1000 --set adversary_lane_change_prob=0
    .venv/bin/python scripts/collision_causes.py --policy primitive --checkpoint RUN_DIR --episodes 1000 \
        --seed 2000000 --out results/learner/causes-primitive-p0.json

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

import argparse
import json
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import advdrive
from advdrive.config import ScenarioConfig
from advdrive.files import write_text_atomic
from advdrive.policies import TEST_SEED, load_agent, resolve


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


def classify(policy, config: ScenarioConfig, episodes: int, seed: int, num_envs: int = 64) -> dict:
    env = gym.make_vec(advdrive.ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", config=config)
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    events, outcomes = [], Counter()
    done, starting = 0, np.zeros(num_envs, bool)
    previous = infos
    while done < episodes:
        speed_before = np.asarray(infos["speed_kmh"]) / 3.6
        switching_before = np.asarray(infos["switching"]).copy()
        previous = infos
        obs, _, term, trunc, infos = env.step(policy(obs, infos, rng))
        for i in np.nonzero((term | trunc) & ~starting)[0]:
            if done >= episodes:
                break
            done += 1
            outcome = str(infos["outcome"][i])
            outcomes[outcome] += 1
            if outcome not in ("collision", "safety"):
                continue
            k = met_vehicle(infos["vehicles"], i, config.safety_distance_m)
            row = None if k is None else {f: float(infos["vehicles"][f][i][k]) for f in
                                          ("dy_m", "dx_m", "gap_m", "speed_mps", "lateral_speed_mps", "length_m")}
            seen = None if k is None else {f: float(previous["vehicles"][f][i][k]) for f in ("dy_m", "dx_m", "gap_m",
                                                                                          "speed_mps")}
            events.append({"outcome": outcome, "cause": cause(bool(switching_before[i] or infos["switching"][i]),
                                                               float(speed_before[i]), row),
                           "vehicle_at_event": row, "vehicle_one_step_before": seen,
                           "in_grid_one_step_before": None if seen is None else
                           bool(-config.grid_behind_m <= seen["dy_m"] < config.grid_ahead_m
                                and abs(seen["dx_m"]) < (config.grid_lanes / 2) * config.lane_width_m),
                           "ego_speed_mps_one_step_before": float(speed_before[i]),
                           "step": int(infos["step"][i])})
        starting = term | trunc
    env.close()
    table = Counter((e["outcome"], e["cause"]) for e in events)
    return {"episodes": done, "outcomes": dict(outcomes),
            "causes": [{"outcome": o, "cause": c, "count": n, "percent_of_episodes": 100 * n / done}
                       for (o, c), n in table.most_common()],
            "events": events}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--checkpoint")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=TEST_SEED)
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--out")
    args = parser.parse_args()
    if args.checkpoint:
        agent = load_agent(args.checkpoint)
        config = agent.cfg.scenario.replace(**{k: v for k, v in
                                                ScenarioConfig.from_overrides(args.set).to_dict().items()
                                                if k in {p.partition("=")[0] for p in args.set}})
        policy = agent
    else:
        config = ScenarioConfig.from_overrides(args.set)
        policy = resolve(args.policy, config)
    result = classify(policy, config, args.episodes, args.seed)
    print(f"{args.policy}: {result['outcomes']} over {result['episodes']} episodes")
    for row in result["causes"]:
        share = row["percent_of_episodes"]
        mine = [e for e in result["events"] if (e["outcome"], e["cause"]) == (row["outcome"], row["cause"])
                and e["vehicle_one_step_before"] is not None]
        seen = [e["vehicle_one_step_before"] for e in mine]
        closing = np.median([e["vehicle_one_step_before"]["speed_mps"] - e["ego_speed_mps_one_step_before"]
                             for e in mine]) if mine else float("nan")
        gap = np.median([v["dy_m"] for v in seen]) if seen else float("nan")
        print(f"  {row['outcome']:9s} {row['cause']:34s} {row['count']:5d}  ({share:.1f}% of episodes); a step "
              f"before: median dy {gap:+.1f} m, its speed - ego's {closing:+.1f} m/s")
    if args.out:
        write_text_atomic(Path(args.out), json.dumps({"policy": args.policy, "checkpoint": args.checkpoint,
                                                      "seed": args.seed, **result}, indent=1))


if __name__ == "__main__":
    main()
