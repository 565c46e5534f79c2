"""Issue 37, item 3: the lab's own episode loops (collision causes, Q against returns) note a test reading in the
run's ledger before the first episode, keep the range in its split and leave the confirmation split alone."""

import pytest
from advdrive_lab.causes import classify

from advdrive.core import ledger, seeds
from advdrive.core.config import ScenarioConfig

CONFIG = ScenarioConfig(max_steps=30)


class Interrupting:
    """A policy with a run folder, interrupted at its first decision; it records the ledger's length then."""

    def __init__(self, run_dir):
        self.run_dirs, self.lines = [run_dir], []

    def __call__(self, obs, infos, rng=None):
        self.lines.append(len(ledger.test_reads(self.run_dirs[0])))
        raise KeyboardInterrupt


def test_collision_causes_on_the_test_split_note_the_reading_before_the_first_episode(tmp_path):
    policy = Interrupting(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        classify(policy, CONFIG, 3, seeds.TEST.base, num_envs=1)
    assert policy.lines == [1]
    [line] = ledger.test_reads(tmp_path)
    assert (line["what"], line["episodes"], line["first_seed"]) == ("collision causes", 3, seeds.TEST.base)


@pytest.mark.parametrize("seed, episodes, refused", [
    (seeds.CONFIRMATION.base, 2, "only a confirmatory study reads"),
    (seeds.TEST.end - 1, 2, "past the end of the test split"),
])
def test_the_lab_reads_no_confirmation_episodes_and_stays_in_its_split(tmp_path, seed, episodes, refused):
    policy = Interrupting(tmp_path)
    with pytest.raises(ValueError, match=refused):
        classify(policy, CONFIG, episodes, seed, num_envs=1)
    assert policy.lines == [] and ledger.reads(tmp_path) == []  # refused before any episode, nothing noted


def test_q_against_returns_notes_its_test_reading_first(tmp_path, monkeypatch):
    from advdrive_lab import q_returns

    class Agent(Interrupting):
        cfg = type("Cfg", (), {"scenario": CONFIG})()

        def wrap_env(self, env):
            return env

    agent = Agent(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        q_returns.episodes_of(agent, 2, seeds.TEST.base, num_envs=1)
    assert agent.lines == [1] and ledger.test_reads(tmp_path)[0]["what"] == "Q against returns"
