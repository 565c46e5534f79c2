"""The named learners (``--preset``, :mod:`advdrive.agents.presets`): each recommended learner is a preset,
one function (:func:`advdrive.agents.learner_settings`) makes a learner from a preset, ``--hp`` and ``--set``
for ``train``, ``sweep`` and ``reproduce``, and every learner option is documented.

The presets are checked against the learners the committed headline results were trained with, as each
``results/headline/*/table1.json`` records them (``learners``: each agent's whole DQNConfig, its seed left
out). A field added to DQNConfig after those runs is absent from their record: only the recorded fields are
compared (a field added later takes its default, which leaves an old run's learner as it was).
"""

import dataclasses
import json
import re
from pathlib import Path

import pytest

from advdrive.agents import AGENTS, PRESETS, DQNConfig, learner_settings, parse_hp, preset, preset_scenario
from advdrive.cli.main import build_parser, main
from advdrive.core.config import ScenarioConfig
from advdrive.experiment.reproduce import reproduce_specs
from advdrive.experiment.tables import Budget, learner_tag

ROOT = Path(__file__).parent.parent
HEADLINE = ROOT / "results" / "headline"
# the 16 ms learner of lab/scripts/headline_issue19.sh, as --hp on top of tuned
SINGLE_STEP_HP = ["decision_interval=1", "n_step=24", "gamma=0.99874", "train_frequency=32", "target_update_steps=800",
                  "advantage_alpha=0.9", "epsilon_start=0.0125", "epsilon_end=0.0025"]
TRUST_HP = [f"{agent}:{pair}" for agent in ("ours-p1", "ours-p3")
            for pair in ("option_prior=1", "lr_decay_steps=400000", "learning_rate_end=1e-5")]


def _config(preset_name: str, agent: str, prob: float, hp=()) -> dict:
    """The learner ``reproduce --full --preset P --set adversary_lane_change_prob=PROB`` trains, as the
    table records it (``to_dict``, seed left out)."""
    fields = learner_settings(preset_name, hp, [f"adversary_lane_change_prob={prob}"], agent=agent)
    d = DQNConfig.from_dict({**fields, "agent": agent, "episodes": 10_000, "seed": 0}).to_dict()
    d.pop("seed")
    return d


def _same_recorded_fields(built: dict, recorded: dict, where: str) -> None:
    """Every field the record holds equals the built learner's (scenario fields one by one)."""
    for key, value in recorded.items():
        if key == "scenario":
            for field, v in value.items():
                assert built["scenario"][field] == v, f"{where}: scenario.{field} {built['scenario'][field]!r} != {v!r}"
        else:
            assert key in built, f"{where}: recorded field {key!r} is no DQNConfig field"
            assert built[key] == value, f"{where}: {key} {built[key]!r} != recorded {value!r}"


@pytest.mark.parametrize("folder, preset_name, prob", [
    ("interval8-p0.01", "tuned", 0.01),
    ("interval8-p0", "tuned", 0.0),
    ("interval1-p0.01", "single-step", 0.01),
    ("interval1-p0.005", "single-step", 0.005),
    ("interval1-p0.02", "single-step", 0.02),
    ("interval1-trust-p0", "single-step-trust", 0.0),
])
def test_each_preset_is_the_learner_its_headline_was_trained_with(folder, preset_name, prob):
    table = json.loads((HEADLINE / folder / "table1.json").read_text())
    assert set(table["learners"]) == set(AGENTS)
    for agent, recorded in table["learners"].items():
        _same_recorded_fields(_config(preset_name, agent, prob), recorded, f"{folder} {agent}")


def test_single_step_is_tuned_with_the_headline_scripts_hp_and_trust_its_per_agent_part():
    for agent in AGENTS:
        assert _config("single-step", agent, 0.01) == _config("tuned", agent, 0.01, SINGLE_STEP_HP)
        trust = _config("single-step-trust", agent, 0.0)
        assert trust == _config("tuned", agent, 0.0, SINGLE_STEP_HP + TRUST_HP)
        assert trust["option_prior"] == (0.0 if agent == "primitive" else 1.0)
    # what the committed 16 ms tables record as their learner: tuned with this --hp
    table = json.loads((HEADLINE / "interval1-trust-p0" / "table1.json").read_text())
    assert table["preset"]["name"] == "tuned" and table["preset"]["hp"] == parse_hp(SINGLE_STEP_HP + TRUST_HP)


def test_the_existing_presets_are_unchanged():
    """paper and tuned as they were before presets had descriptions and per-agent parts (their runs resume)."""
    assert preset("paper") == {} and preset_scenario("paper") == {}
    assert preset("tuned") == {"decision_interval": 8, "n_step": 3, "snapshot_every": 500, "buffer_size": 500_000}
    assert list(preset("tuned")) == ["decision_interval", "n_step", "snapshot_every", "buffer_size"]
    assert preset_scenario("tuned") == {"grid_motion_channel": True}
    for agent in AGENTS:
        assert learner_settings("tuned", ["n_step=5"], agent=agent) == {**preset("tuned"), "n_step": 5}


def test_tuned_relspeed_is_the_thirteenth_rounds_channel_arm():
    """The learner the relative-speed rounds trained as ``--preset tuned --set grid_relative_speed_channel=true``."""
    for agent in AGENTS:
        named = learner_settings("tuned-relspeed", (), [], agent=agent)
        assert named == learner_settings("tuned", (), ["grid_relative_speed_channel=true"], agent=agent)
        assert named["scenario"].grid_relative_speed_channel and named["scenario"].grid_motion_channel
    assert not learner_settings("tuned", (), [], agent="primitive")["scenario"].grid_relative_speed_channel


def test_every_preset_has_a_description_and_only_known_fields():
    for name, entry in PRESETS.items():
        assert entry["description"] and "\n" not in entry["description"], name
        for agent in AGENTS:
            DQNConfig.from_dict({**learner_settings(name, (), [], agent=agent), "agent": agent})


def test_hp_goes_on_top_of_the_preset_and_its_agent_part():
    base = learner_settings("single-step-trust", agent="ours-p1")
    assert (base["option_prior"], base["lr_decay_steps"], base["decision_interval"]) == (1.0, 400_000, 1)
    assert learner_settings("single-step-trust", ["option_prior=2"], agent="ours-p1")["option_prior"] == 2.0
    assert learner_settings("single-step-trust", ["ours-p1:option_prior=3", "option_prior=2"],
                            agent="ours-p1")["option_prior"] == 3.0  # the agent's own pair is on top of a shared one
    assert learner_settings("single-step-trust", ["ours-p3:option_prior=3"], agent="ours-p1")["option_prior"] == 1.0
    assert "option_prior" not in learner_settings("single-step-trust", agent="primitive")
    scenario = learner_settings("single-step", (), ["grid_motion_channel=false", "max_steps=100"],
                                agent="primitive")["scenario"]
    assert scenario.grid_motion_channel is False and scenario.max_steps == 100


def test_bad_input_is_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="unknown preset 'fast'; choose from paper, tuned, tuned-relspeed, single-"):
        learner_settings("fast", agent="primitive")
    with pytest.raises(ValueError, match="unknown agent 'ours-p2'"):
        learner_settings("paper", agent="ours-p2")
    with pytest.raises(ValueError, match="'ours-p2' is not an agent"):
        learner_settings("paper", ["ours-p2:option_prior=1"], agent="ours-p1")
    with pytest.raises(ValueError, match="unknown DQNConfig field 'batchsize'"):
        learner_settings("paper", ["ours-p1:batchsize=3"], agent="ours-p1")


def test_reproduce_trains_each_agent_with_the_presets_part_in_a_folder_named_by_the_preset():
    budget = Budget("tiny", 100, 20)
    scenario = ScenarioConfig.from_overrides(["adversary_lane_change_prob=0"], base=preset_scenario("single-step"))
    specs = reproduce_specs(budget, [0, 1], scenario, "single-step-trust")
    cfg = {(s.method, s.seed): s.dqn_config() for s in specs if s.learns}
    assert [cfg[a, 1].option_prior for a in AGENTS] == [0.0, 1.0, 1.0]
    assert {c.decision_interval for c in cfg.values()} == {1}
    # the same jobs as the committed headline's tuned + --hp, which trained in the folder of that name
    same = reproduce_specs(budget, [0, 1], scenario, "tuned", parse_hp(SINGLE_STEP_HP + TRUST_HP))
    assert [s.to_dict() for s in specs] == [s.to_dict() for s in same]
    assert learner_tag("single-step-trust", {}) == "single-step-trust"
    assert learner_tag("tuned", parse_hp(SINGLE_STEP_HP)) == "tuned+hp766d1292"


def test_every_command_offers_every_preset_with_its_description(capsys):
    parser = build_parser()
    for command in ("train", "sweep", "reproduce"):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "{" + ",".join(PRESETS) + "}" in text, command
        for name, entry in PRESETS.items():
            assert f"{name}: {entry['description']}" in text, (command, name)


def test_train_with_a_per_agent_preset_applies_that_agents_part(tmp_path):
    tiny = ["--episodes", "2", "--hp", "buffer_size=1000", "--hp", "learning_starts=50", "--set", "max_steps=100"]
    for agent, prior in (("ours-p1", 1.0), ("primitive", 0.0)):
        out = tmp_path / agent
        assert main(["train", "--agent", agent, "--preset", "single-step-trust", "--out", str(out), *tiny]) == 0
        saved = json.loads((out / "config.json").read_text())
        assert (saved["option_prior"], saved["decision_interval"], saved["n_step"]) == (prior, 1, 24)
        assert saved["lr_decay_steps"] == (400_000 if prior else 0) and saved["buffer_size"] == 1000


def test_train_and_sweep_refuse_an_agent_hp_for_an_agent_they_do_not_train(tmp_path, capsys):
    assert main(["train", "--agent", "ours-p1", "--hp", "ours-p3:option_prior=1", "--out", str(tmp_path / "a")]) == 2
    assert "this run trains ours-p1" in capsys.readouterr().err
    assert main(["train", "--agent", "ours-p1", "--hp", "ours-p1:seed=3", "--out", str(tmp_path / "b")]) == 2
    assert "give it with --seed or --seeds" in capsys.readouterr().err
    assert main(["sweep", "--methods", "ours-p1,p1", "--hp", "ours-p3:option_prior=1", "--seeds", "1",
                 "--out", str(tmp_path / "c")]) == 2
    assert "the sweep trains no ours-p3" in capsys.readouterr().err


def test_sweep_gives_each_agent_its_part_of_the_preset():
    from advdrive.experiment.jobs import make_specs

    agent_dqn = {m: learner_settings("single-step-trust", agent=m) for m in ("ours-p1", "primitive")}
    specs = make_specs(["ours-p1", "primitive", "p1"], [0], [0.0], train_episodes=10, test_episodes=5,
                       agent_dqn=agent_dqn)
    assert [(s.method, s.dqn.get("option_prior")) for s in specs] == [("ours-p1", 1.0), ("primitive", None),
                                                                     ("p1", None)]
    with pytest.raises(ValueError, match="seed: set by each job, not by --hp"):
        make_specs(["primitive"], [0], [0.0], train_episodes=10, test_episodes=5, agent_dqn={"primitive": {"seed": 1}})


def test_every_learner_option_is_documented():
    """Each DQNConfig field is a documented option: docs/agents.md names it."""
    text = (ROOT / "docs" / "agents.md").read_text()
    spans = re.findall(r"`([^`\n]+)`", text)  # the code spans, in order
    missing = [f.name for f in dataclasses.fields(DQNConfig)
               if not any(re.search(rf"\b{f.name}\b", span) for span in spans)]
    assert not missing, f"DQNConfig fields docs/agents.md does not describe: {missing}"


def test_docs_list_every_preset():
    text = (ROOT / "docs" / "agents.md").read_text()
    for name in PRESETS:
        assert f"| `{name}` |" in text, name
