import json
import math

import pytest

from advdrive.cli import main, parse_overrides
from advdrive.evaluation import SCRIPTED_POLICIES, Rate, run_episodes


def test_simulate_prints_rates_and_writes_json(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert main(["simulate", "--policy", "always-right", "--episodes", "40", "--num-envs", "8",
                 "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| collision |" in printed and "avg. speed km/h" in printed
    data = json.loads(out.read_text())
    assert data["episodes"] == 40 and data["env_seeds"] == list(range(3, 11))
    rates = data["rates"]
    assert sum(rates[o]["count"] for o in ("success", "collision", "safety", "timeout")) == 40
    assert data["config"]["n_adversaries"] == 7


def test_simulate_is_reproducible():
    a = run_episodes(SCRIPTED_POLICIES["random"], 30, seed=1, num_envs=4, progress=False)
    b = run_episodes(SCRIPTED_POLICIES["random"], 30, seed=1, num_envs=4, progress=False)
    assert a.per_episode == b.per_episode


def test_episode_quotas_do_not_favour_short_episodes():
    result = run_episodes(SCRIPTED_POLICIES["random"], 10, seed=0, num_envs=4, progress=False)
    assert sorted(result.per_episode["env"]) == [0, 0, 0, 1, 1, 1, 2, 2, 3, 3]


def test_no_action_policy_on_an_empty_road_times_out():
    result = run_episodes(SCRIPTED_POLICIES["no-action"], 4, seed=0, num_envs=4, progress=False,
                          config=parse_overrides(["max_steps=300", "n_others=0", "n_adversaries=0"]))
    assert result.rates["timeout"].count == 4 and result.mean_length_steps == 300
    assert result.mean_return == pytest.approx(-10 - 299 * 0.001)


def test_bad_override_is_a_clear_error(capsys):
    assert main(["simulate", "--set", "nlanes=3"]) == 2
    assert "did you mean n_lanes" in capsys.readouterr().err
    with pytest.raises(ValueError, match="takes a number"):
        parse_overrides(["n_lanes=four"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["n_lanes"])


def test_wilson_interval_against_a_hand_computed_case():
    r = Rate.of(10, 100)  # p = 0.1, n = 100: Wilson 95% interval [0.0552, 0.1744]
    assert (round(r.low, 4), round(r.high, 4)) == (0.0552, 0.1744)
    assert math.isnan(Rate.of(0, 0).rate)


def test_evaluate_planners_side_by_side(tmp_path, capsys):
    out = tmp_path / "planners.json"
    assert main(["evaluate", "--policy", "p1,p2", "--episodes", "12", "--num-envs", "6", "--out", str(out)]) == 0
    assert "| metric | p1 | p2 |" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert set(data) == {"p1", "p2"} and data["p1"]["episodes"] == 12 and data["p1"]["env_seeds"][0] == 10_000
    assert (tmp_path / "planners.md").read_text().startswith("| metric | p1 | p2 |")
    assert main(["evaluate", "--policy", "p1,p7", "--episodes", "5"]) == 2
    assert "unknown policy 'p7'" in capsys.readouterr().err
