"""A confirmatory study's protocol: its file format, checked key by key (:func:`load_protocol`; a
:class:`ProtocolError` names the bad key and what is allowed), and its family of tests (:func:`family`, each
with a stable id). Running and analysing the study: :mod:`advdrive.experiment.confirm`; docs/confirmation.md.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from advdrive.agents import AGENTS, DQNConfig, learner_settings, parse_hp, preset_scenario
from advdrive.agents.presets import PRESETS
from advdrive.core import seeds as seed_splits
from advdrive.core.config import ScenarioConfig
from advdrive.planners import PLANNERS

CURVE_BLOCK = 50  # training episodes per point of a training curve (Figure 2's, claim 1's)
SPLIT = "confirmation"
CORRECTIONS = ("holm",)
HELD_OUT_TESTS = ("crossed bootstrap",)  # claim 2: evaluate.crossed.compare_agents / compare_to_planner
TRAINING_TESTS = ("welch",)  # claim 1: stats.compare_over_seeds (each seed trains on its own episodes)
METRICS = {"collision": -1, "success": 1}  # held-out outcome -> the claimed direction (-1: fewer, +1: more)
ALL_OF_TRAINING = "training collision % over all of training"
FIRST_EPISODES = re.compile(r"training collision % over the first (\d{1,3}(?:,\d{3})*|\d+) episodes")
# each episode's outcome as one letter of a cell's outcome strings
OUTCOME_CODES = {"collision": "c", "success": "s", "safety": "x", "timeout": "t"}
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")
MACHINE_RULE = ("confirmed: the Holm-adjusted p < alpha and the difference in the claimed direction; reversed: the "
                "Holm-adjusted p < alpha and the difference in the other direction; not confirmed: otherwise (an "
                "adjusted p >= alpha, or no test possible)")
CELL_FILE = "cell.json"
UNCOMMITTED = "a confirmatory study's protocol is committed before its first run"

REQUIRED_KEYS = ("name", "recipes", "adversary_rates", "training_seeds", "training_episodes", "split", "episodes",
                 "agents", "planners", "claims", "test", "correction", "alpha", "decision_rule")
OPTIONAL_KEYS = ("description",)
RECIPE_KEYS = ("name", "preset", "hp", "set", "adversary_rates")


class ProtocolError(ValueError):
    """A protocol file that is not valid: the message names the file, the key and what is allowed."""


class JobsFailed(RuntimeError):
    """Some jobs of a cell failed (each named, with its error); the cells whose jobs all finished are written."""


@dataclass(frozen=True)
class Recipe:
    """One learner: a preset (:data:`advdrive.agents.presets.PRESETS`) with ``hp`` (``KEY=VALUE`` for every
    agent, ``AGENT:KEY=VALUE`` for one, as ``reproduce --hp``) and ``set`` (ScenarioConfig ``KEY=VALUE``) on top;
    ``adversary_rates``: the protocol's rates it runs at (None: all of them), e.g. a 16 ms learner that is best at
    one rate and another that is best at the other."""

    name: str
    preset: str
    hp: tuple[str, ...] = ()
    set: tuple[str, ...] = ()
    adversary_rates: tuple[float, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        found = {"name": self.name, "preset": self.preset, "hp": list(self.hp), "set": list(self.set)}
        if self.adversary_rates is not None:
            found["adversary_rates"] = list(self.adversary_rates)
        return found

    def scenario(self) -> ScenarioConfig:
        return ScenarioConfig.from_overrides(list(self.set), base=preset_scenario(self.preset))


@dataclass(frozen=True)
class Protocol:
    name: str
    recipes: tuple[Recipe, ...]
    adversary_rates: tuple[float, ...]
    training_seeds: tuple[int, ...]
    training_episodes: int
    split: str
    episodes: int
    agents: tuple[str, ...]
    planners: tuple[str, ...]
    measures: tuple[str, ...]  # claim 1's, () when the protocol makes no claim 1
    opponents: tuple[str, ...]  # claim 2's, () when it makes no claim 2
    metrics: tuple[str, ...]  # claim 2's
    test: dict[str, str]
    correction: str
    alpha: float
    decision_rule: str
    description: str = ""

    @property
    def ours(self) -> tuple[str, ...]:
        """The agents with options (each claim is made of them), in the protocol's order."""
        return tuple(a for a in self.agents if AGENTS[a])

    @property
    def first_seed(self) -> int:
        return seed_splits.first_seed(self.split)

    def rates_of(self, recipe: Recipe) -> tuple[float, ...]:
        """The adversary rates ``recipe`` runs at, in the protocol's order."""
        return tuple(r for r in self.adversary_rates if recipe.adversary_rates is None or r in recipe.adversary_rates)

    def cells(self) -> list[tuple[Recipe, float]]:
        """Every cell (a recipe at one rate), in order: recipe, then rate."""
        return [(recipe, rate) for recipe in self.recipes for rate in self.rates_of(recipe)]


@dataclass(frozen=True)
class Test:
    """One test of the family: ``ours`` against ``other`` on one metric of one cell."""

    id: str
    recipe: str
    rate: float
    claim: int
    ours: str
    other: str
    metric: str  # as the table prints it
    better: int  # -1: lower is the claim, +1: higher
    test: str  # "welch" (a training measure) or "crossed bootstrap" (held-out episodes)
    upto: int | None = None  # claim 1: the first episodes the measure covers (None: all of training)
    outcome: str | None = None  # claim 2: the held-out outcome counted

    @property
    def comparison(self) -> str:
        return f"{self.ours} vs {self.other}"

    @property
    def cell(self) -> str:
        return cell_name(self.recipe, self.rate)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "recipe": self.recipe, "rate": self.rate, "cell": self.cell, "claim": self.claim,
                "comparison": self.comparison, "ours_method": self.ours, "other_method": self.other,
                "metric": self.metric, "claimed": "lower" if self.better < 0 else "higher", "test": self.test}


# ---- the protocol file -------------------------------------------------------------------------
def load_protocol(path: str | Path) -> Protocol:
    """Read and validate a protocol file; a :class:`ProtocolError` names the first bad key and what is allowed."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise ProtocolError(f"protocol {path}: cannot read it ({err.strerror or err})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ProtocolError(f"protocol {path}: not JSON ({err})") from None
    return parse_protocol(data, str(path))


def parse_protocol(data: Any, where: str = "protocol") -> Protocol:
    """Validate a protocol's contents (what its JSON file holds)."""
    def bad(key: str, problem: str) -> ProtocolError:
        return ProtocolError(f"protocol {where}: {key}: {problem}")

    if not isinstance(data, dict):
        raise ProtocolError(f"protocol {where}: a JSON object is expected, with the keys {', '.join(REQUIRED_KEYS)}")
    unknown = [k for k in data if k not in REQUIRED_KEYS + OPTIONAL_KEYS]
    if unknown:
        raise bad(unknown[0], f"unknown key; the keys are {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise bad(missing[0], "missing; a protocol gives every one of " + ", ".join(REQUIRED_KEYS))

    name = _name(data["name"], lambda p: bad("name", p))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise bad("description", "a text is expected")
    split = data["split"]
    if split != SPLIT:
        raise bad("split", f"must be {SPLIT!r} (a confirmatory study reads the confirmation split, once per model), "
                           f"got {split!r}")
    agents = _subset(data["agents"], AGENTS, lambda p: bad("agents", p), empty=False)
    planners = _subset(data["planners"], PLANNERS, lambda p: bad("planners", p), empty=True)
    if not any(AGENTS[a] for a in agents):
        raise bad("agents", f"names no agent with options ({', '.join(a for a in AGENTS if AGENTS[a])}): every claim "
                            f"is made of one")
    training_episodes = _int(data["training_episodes"], 1, None, lambda p: bad("training_episodes", p))
    episodes = _int(data["episodes"], 1, seed_splits.CONFIRMATION.size, lambda p: bad("episodes", p))
    rates = _rates(data["adversary_rates"], lambda p: bad("adversary_rates", p))
    recipes = _recipes(data["recipes"], agents, rates, bad)
    training_seeds = _training_seeds(data["training_seeds"], recipes, agents, bad)
    measures, opponents, metrics = _claims(data["claims"], agents, planners, training_episodes, bad)
    test = _tests(data["test"], bool(measures), bool(opponents), bad)
    if data["correction"] not in CORRECTIONS:
        raise bad("correction", f"must be one of {', '.join(CORRECTIONS)} (over the whole family), "
                                f"got {data['correction']!r}")
    alpha = data["alpha"]
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 1:
        raise bad("alpha", f"a number between 0 and 1 is expected (e.g. 0.05), got {alpha!r}")
    rule = data["decision_rule"]
    if not isinstance(rule, str) or not rule.strip():
        raise bad("decision_rule", f"a text is expected: the rule in words (the machine rule: {MACHINE_RULE})")
    return Protocol(name, recipes, rates, training_seeds, training_episodes, split, episodes, agents, planners,
                    measures, opponents, metrics, test, data["correction"], float(alpha), rule, description)


def _name(value: Any, bad) -> str:
    if not isinstance(value, str) or not NAME.fullmatch(value):
        raise bad("a name of letters, digits and _.+- (a folder's name, up to 64 characters, starting with a letter "
                  f"or digit) is expected, got {value!r}")
    return value


def _int(value: Any, lo: int, hi: int | None, bad) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        raise bad(f"a whole number in {lo:,}..{'' if hi is None else f'{hi:,}'} is expected, got {value!r}")
    return value


def _list(value: Any, bad, empty: bool) -> list:
    if not isinstance(value, list) or (not value and not empty):
        raise bad(f"a {'' if empty else 'non-empty '}JSON list is expected, got {value!r}")
    return value


def _subset(value: Any, allowed, bad, empty: bool) -> tuple[str, ...]:
    items = _list(value, bad, empty)
    for item in items:
        if item not in allowed:
            raise bad(f"{item!r} is not one of {', '.join(allowed)}")
    if len(set(items)) != len(items):
        raise bad(f"{next(i for i in items if items.count(i) > 1)!r} is named twice")
    return tuple(items)


def _rates(value: Any, bad) -> tuple[float, ...]:
    rates = _list(value, bad, empty=False)
    for rate in rates:
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0.0 <= rate <= 1.0:
            raise bad(f"adversary lane-change probabilities in [0, 1] are expected, got {rate!r}")
    if len({float(r) for r in rates}) != len(rates):
        raise bad(f"{next(r for r in rates if rates.count(r) > 1)!r} is named twice")
    return tuple(float(r) for r in rates)


def _recipes(value: Any, agents: tuple[str, ...], rates: tuple[float, ...], bad) -> tuple[Recipe, ...]:
    recipes = []
    for i, entry in enumerate(_list(value, lambda p: bad("recipes", p), empty=False)):
        key = f"recipes[{i}]"
        if not isinstance(entry, dict):
            raise bad(key, f"an object with the keys {', '.join(RECIPE_KEYS)} (the last three optional) is expected")
        for k in entry:
            if k not in RECIPE_KEYS:
                raise bad(f"{key}.{k}", f"unknown key; a recipe's keys are {', '.join(RECIPE_KEYS)}")
        for k in ("name", "preset"):
            if k not in entry:
                raise bad(f"{key}.{k}", "missing; a recipe has a name and a preset (hp, set, adversary_rates optional)")
        name = _name(entry["name"], lambda p, key=key: bad(f"{key}.name", p))
        if entry["preset"] not in PRESETS:
            raise bad(f"{key}.preset", f"{entry['preset']!r} is not one of {', '.join(PRESETS)}")
        pairs = {}
        for k in ("hp", "set"):
            items = _list(entry.get(k, []), lambda p, k=k, key=key: bad(f"{key}.{k}", p), empty=True)
            if not all(isinstance(x, str) for x in items):
                raise bad(f"{key}.{k}", f"KEY=VALUE texts are expected, got {items!r}")
            pairs[k] = tuple(items)
        own = None
        if "adversary_rates" in entry:
            own = _rates(entry["adversary_rates"], lambda p, key=key: bad(f"{key}.adversary_rates", p))
            if any(r not in rates for r in own):
                raise bad(f"{key}.adversary_rates", f"some of the protocol's adversary_rates "
                                                    f"({', '.join(f'{r:g}' for r in rates)}) are expected, got "
                                                    f"{entry['adversary_rates']!r}")
        recipe = Recipe(name, entry["preset"], pairs["hp"], pairs["set"], own)
        try:
            if any(p.partition("=")[0] == "adversary_lane_change_prob" for p in recipe.set):
                raise ValueError("the adversary probability comes from adversary_rates, not set")
            recipe.scenario()
        except ValueError as err:
            raise bad(f"{key}.set", str(err)) from None
        try:
            hp = parse_hp(list(recipe.hp))
            idle = [a for a in AGENTS if a in hp and a not in agents]
            if idle:
                raise ValueError(f"{idle[0]}:KEY=VALUE: the protocol trains no {idle[0]} (agents: {', '.join(agents)})")
            fixed = sorted({k for a in agents for k in learner_settings(recipe.preset, hp, agent=a)}
                           & {"agent", "seed", "episodes", "scenario"})
            if fixed:
                raise ValueError(f"{', '.join(fixed)} come from the protocol (agents, training_seeds, "
                                 "training_episodes, set), not hp")
            for a in agents:
                DQNConfig.from_dict({**learner_settings(recipe.preset, hp, agent=a), "agent": a})
        except ValueError as err:
            raise bad(f"{key}.hp", str(err)) from None
        recipes.append(recipe)
    names = [r.name for r in recipes]
    if len(set(names)) != len(names):
        raise bad("recipes", f"two recipes are named {next(n for n in names if names.count(n) > 1)!r}")
    idle = [r for r in rates if all(x.adversary_rates is not None and r not in x.adversary_rates for x in recipes)]
    if idle:
        raise bad("adversary_rates", f"no recipe runs at {idle[0]:g}")
    return tuple(recipes)


def _training_seeds(value: Any, recipes: tuple[Recipe, ...], agents: tuple[str, ...], bad) -> tuple[int, ...]:
    items = _list(value, lambda p: bad("training_seeds", p), empty=False)
    for s in items:
        if isinstance(s, bool) or not isinstance(s, int):
            raise bad("training_seeds", f"an explicit list of whole numbers is expected (e.g. 100, 101, ..., 109), "
                                        f"got {s!r}")
    if len(set(items)) != len(items):
        raise bad("training_seeds", f"seed {next(s for s in items if items.count(s) > 1)} is named twice")
    for recipe in recipes:
        for agent in agents:
            num_envs = DQNConfig.from_dict({**learner_settings(recipe.preset, recipe.hp, agent=agent),
                                            "agent": agent}).num_envs
            for s in items:
                try:
                    seed_splits.check_training_seed(s, num_envs)
                except ValueError as err:
                    raise bad("training_seeds", f"{err} ({recipe.name}, {agent})") from None
    return tuple(items)


def _claims(value: Any, agents, planners, training_episodes: int, bad) -> tuple[tuple, tuple, tuple]:
    if not isinstance(value, dict) or not value or any(k not in ("1", "2") for k in value):
        raise bad("claims", 'an object with claim "1" (its "measures") and/or claim "2" (its "opponents" and '
                            f'"metrics") is expected, got {value!r}')
    measures, opponents, metrics = (), (), ()
    if "1" in value:
        one = value["1"]
        if not isinstance(one, dict) or set(one) != {"measures"}:
            raise bad("claims.1", f'an object with "measures" (a list) is expected, got {one!r}')
        allowed = f"{ALL_OF_TRAINING!r} or 'training collision % over the first N episodes'"
        measures = tuple(_list(one["measures"], lambda p: bad("claims.1.measures", p), empty=False))
        for m in measures:
            first = FIRST_EPISODES.fullmatch(m) if isinstance(m, str) else None
            if m != ALL_OF_TRAINING and not first:
                raise bad("claims.1.measures", f"{m!r} is not a measure; choose {allowed}")
            if first:
                n = int(first[1].replace(",", ""))
                if not 0 < n <= training_episodes or n % CURVE_BLOCK:
                    raise bad("claims.1.measures", f"{m!r}: N must be a multiple of {CURVE_BLOCK} (the blocks of the "
                                                   f"training curve) in {CURVE_BLOCK}..{training_episodes:,} "
                                                   "(training_episodes)")
        if len(set(measures)) != len(measures):
            raise bad("claims.1.measures", "a measure is named twice")
        if training_episodes < CURVE_BLOCK:
            raise bad("claims.1", f"measures training curves in blocks of {CURVE_BLOCK} episodes: training_episodes "
                                  f"must be at least {CURVE_BLOCK}, got {training_episodes}")
        if "primitive" not in agents:
            raise bad("claims.1", "compares each agent with options with primitive: add primitive to agents")
    if "2" in value:
        two = value["2"]
        if not isinstance(two, dict) or set(two) != {"opponents", "metrics"}:
            raise bad("claims.2", f'an object with "opponents" and "metrics" (lists) is expected, got {two!r}')
        allowed = ["primitive", *planners] if "primitive" in agents else list(planners)
        opponents = _subset(two["opponents"], allowed or ["(none: add primitive to agents or a planner)"],
                            lambda p: bad("claims.2.opponents", p + " (primitive among agents, or the planners)"),
                            empty=False)
        metrics = _subset(two["metrics"], METRICS, lambda p: bad("claims.2.metrics", p), empty=False)
    return measures, opponents, metrics


def _tests(value: Any, claim1: bool, claim2: bool, bad) -> dict[str, str]:
    expected = {**({"training": TRAINING_TESTS} if claim1 else {}), **({"held_out": HELD_OUT_TESTS} if claim2 else {})}
    text = ", ".join(f'"{k}": {" or ".join(repr(t) for t in v)}' for k, v in expected.items())
    if not isinstance(value, dict) or set(value) != set(expected):
        raise bad("test", f"an object {{{text}}} is expected (training: claim 1's measures from training logs; "
                          f"held_out: claim 2's on the confirmation episodes), got {value!r}")
    for k, allowed in expected.items():
        if value[k] not in allowed:
            raise bad(f"test.{k}", f"must be one of {', '.join(repr(t) for t in allowed)}, got {value[k]!r}")
    return dict(value)


# ---- the family of tests -------------------------------------------------------------------------
def rate_text(rate: float) -> str:
    """A rate as ids and folder names write it: ``%g`` where that is exact (as a sweep's job ids)."""
    return f"{rate:g}" if float(f"{rate:g}") == rate else repr(rate)


def cell_name(recipe: str, rate: float) -> str:
    return f"{recipe}-p{rate_text(rate)}"


def _slug(measure: str) -> str:
    first = FIRST_EPISODES.fullmatch(measure)
    return f"training-collision-first{first[1].replace(',', '')}" if first else "training-collision-all"


def family(protocol: Protocol) -> list[Test]:
    """Every test of the protocol, in order: recipe x rate x claim x comparison x metric, each with a stable
    id ``<recipe>/p<rate>/claim<n>/<ours>-vs-<other>/<metric>``. Claim 1: each agent with options against
    primitive on each measure (lower is the claim); claim 2: each agent with options against each opponent on
    each metric (fewer collisions, more successes)."""
    tests = []
    for recipe, rate in protocol.cells():
        prefix = f"{recipe.name}/p{rate_text(rate)}"
        for ours in protocol.ours:
            for measure in protocol.measures:
                first = FIRST_EPISODES.fullmatch(measure)
                tests.append(Test(f"{prefix}/claim1/{ours}-vs-primitive/{_slug(measure)}", recipe.name, rate, 1,
                                  ours, "primitive", measure, -1, protocol.test["training"],
                                  upto=int(first[1].replace(",", "")) if first else None))
        for ours in protocol.ours:
            for other in protocol.opponents:
                for metric in protocol.metrics:
                    tests.append(Test(f"{prefix}/claim2/{ours}-vs-{other}/{metric}", recipe.name, rate, 2, ours,
                                      other, f"confirmation {metric} %", METRICS[metric],
                                      protocol.test["held_out"], outcome=metric))
    return tests
