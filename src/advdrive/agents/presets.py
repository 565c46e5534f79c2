"""The named learners (``--preset``) and :func:`learner_settings`, the one function that makes a learner's
settings from a preset, ``--hp`` and ``--set``: ``train``, ``sweep`` and ``reproduce`` all call it.

A preset holds DQNConfig fields shared by every agent, the observation fields of the scenario it sets
(``"scenario"``), fields of one agent only (``"agents": {AGENT: {FIELD: VALUE}}``, as ``--hp AGENT:KEY=VALUE``
gives them) and a one-line ``"description"``. Where each came from: docs/agents.md ("Presets").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from advdrive.agents.config import AGENTS, DQNConfig
from advdrive.core.config import ScenarioConfig

# the keys of a preset entry that are not DQNConfig fields
_PARTS = ("description", "scenario", "agents")
# one decision per simulator step with tuned's horizon (24 steps of 16 ms = 3 of 128 ms, gamma = 0.99 ** (1 / 8)),
# update rate, target network period and random actions per simulated second, and advantage learning
_SINGLE_STEP = {"decision_interval": 1, "n_step": 24, "gamma": 0.99874, "train_frequency": 32,
                "target_update_steps": 800, "advantage_alpha": 0.9, "epsilon_start": 0.0125, "epsilon_end": 0.0025}
# a prior of trust in the planner, and the learning rate falling tenfold over the first 400,000 env steps
_TRUST = {"option_prior": 1.0, "lr_decay_steps": 400_000, "learning_rate_end": 1e-5}

# name -> DQNConfig overrides, with the parts named in _PARTS. "tuned" sets buffer 500,000 because the grid is
# twice as large and 10,000 episodes at interval 8 store fewer transitions than that (the buffer never fills,
# as the paper's 10^6 never would).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"description": "the paper's learner (the default): every option off, one decision per "
                              "simulator step (16 ms)"},
    "tuned": {"description": "one decision per 8 simulator steps (128 ms), 3-step returns, the motion channel, "
                             "checkpoint selection (the learner ablation's choice)",
              "decision_interval": 8, "n_step": 3, "snapshot_every": 500, "buffer_size": 500_000,
              "scenario": {"grid_motion_channel": True}},
}
PRESETS["tuned-relspeed"] = {
    "description": "tuned, and a grid channel of each vehicle's speed relative to the ego's (a deviation from the "
                   "paper: what P3 judges a gap by; the thirteenth round's choice on validation episodes)",
    **{k: v for k, v in PRESETS["tuned"].items() if k not in _PARTS},
    "scenario": {**PRESETS["tuned"]["scenario"], "grid_relative_speed_channel": True}}
PRESETS["single-step"] = {
    "description": "tuned at one decision per simulator step (16 ms), its horizon, update rate and exploration "
                   "kept in simulated time, advantage learning (the 16 ms headline's learner)",
    **{k: v for k, v in PRESETS["tuned"].items() if k not in _PARTS}, **_SINGLE_STEP,
    "scenario": dict(PRESETS["tuned"]["scenario"])}
PRESETS["single-step-trust"] = {
    "description": "single-step, and for ours-p1 and ours-p3 a prior of trust in the planner and a falling "
                   "learning rate (the 16 ms learner without adversaries)",
    **{k: v for k, v in PRESETS["single-step"].items() if k != "description"},
    "agents": {"ours-p1": dict(_TRUST), "ours-p3": dict(_TRUST)}}


def _entry(name: str) -> dict[str, Any]:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]


def preset(name: str) -> dict[str, Any]:
    """The preset's DQNConfig overrides shared by every agent (its observation settings apart:
    :func:`preset_scenario`; its per-agent ones: :func:`preset_agents`)."""
    return {k: v for k, v in _entry(name).items() if k not in _PARTS}


def preset_scenario(name: str) -> dict[str, Any]:
    """The ScenarioConfig fields a preset sets (what the agent observes); ``--set`` goes on top."""
    return dict(_entry(name).get("scenario", {}))


def preset_agents(name: str) -> dict[str, dict[str, Any]]:
    """The DQNConfig overrides a preset sets for one agent only, ``{AGENT: {FIELD: VALUE}}``."""
    return {agent: dict(fields) for agent, fields in _entry(name).get("agents", {}).items()}


def preset_help(whose: str = "") -> str:
    """A ``--preset`` help text: each preset's name and its one line (``whose``: what the settings are of)."""
    lines = "; ".join(f"{name}: {entry.get('description', '')}" for name, entry in PRESETS.items())
    return f"learner settings{' ' + whose if whose else ''}, --hp on top (docs/agents.md). {lines}".replace("%", "%%")


def parse_hp(pairs: Sequence[str]) -> dict[str, Any]:
    """``--hp`` pairs: ``KEY=VALUE`` for every agent, ``AGENT:KEY=VALUE`` for one agent (each agent at its own
    settings), the latter kept as ``{AGENT: {KEY: VALUE}}``."""
    shared, own = [], {}
    for pair in pairs:
        agent, colon, rest = pair.partition(":")
        if not colon or "=" in agent:  # KEY=VALUE (a value may hold a colon)
            shared.append(pair)
        elif agent in AGENTS:
            own.setdefault(agent, []).append(rest)
        else:
            raise ValueError(f"--hp {pair!r}: {agent!r} is not an agent; give KEY=VALUE for every agent or "
                             f"AGENT:KEY=VALUE with AGENT one of {', '.join(AGENTS)}")
    return {**DQNConfig.overrides_from(shared),
            **{agent: DQNConfig.overrides_from(agent_pairs) for agent, agent_pairs in own.items()}}


def learner_settings(preset_name: str, hp: Sequence[str] | Mapping[str, Any] = (),
                     set_pairs: Sequence[str] | None = None, *, agent: str) -> dict[str, Any]:
    """The DQNConfig fields of ``agent``'s learner, each source on top of the one before: the preset's shared
    fields, the preset's fields for ``agent``, ``hp``'s shared fields, ``hp``'s fields for ``agent``. ``hp``:
    ``--hp`` pairs, or what :func:`parse_hp` made of them. With ``set_pairs`` (``--set``, maybe none), also
    ``"scenario"``: the preset's observation settings with ``--set`` on top. The run's own fields (agent, seed,
    episodes) are the caller's."""
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; choose from {', '.join(AGENTS)}")
    hp = dict(hp) if isinstance(hp, Mapping) else parse_hp(hp)
    fields = {**preset(preset_name), **preset_agents(preset_name).get(agent, {}),
              **{k: v for k, v in hp.items() if k not in AGENTS}, **hp.get(agent, {})}
    if set_pairs is not None:
        if "scenario" in fields:
            raise ValueError("--hp scenario=...: give scenario fields with --set, not --hp")
        fields["scenario"] = ScenarioConfig.from_overrides(list(set_pairs), base=preset_scenario(preset_name))
    return fields
