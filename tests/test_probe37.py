"""Issue 37's defects (a hostile probe of main at 4c07bab, tried as a new user would), each reproduced:
seed ranges that leave their split, test readings with no ledger line, altered shipped weights, ``init_from``
through ``str.format``, unbounded episodes, colliding temporary names, non-UTF-8 paths, default seeds."""

import argparse
import fnmatch
import inspect
import json
import shutil

import numpy as np
import pytest

from advdrive.agents import DQNConfig, GreedyAgent
from advdrive.agents.policies import SCRIPTED_POLICIES
from advdrive.cli.main import build_parser, main
from advdrive.core import files, ledger, pretrained, seeds
from advdrive.core.arguments import episode_seed
from advdrive.core.config import ScenarioConfig
from advdrive.evaluate.evaluation import run_episodes

QUICK = ["--set", "max_steps=30", "--num-envs", "2"]
CONFIG = ScenarioConfig(max_steps=30)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if "ep/s" not in line and "it/s" not in line]
    assert len(lines) == 1 and lines[0].startswith("advdrive: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def run(tmp_path):
    """A training run of primitive: a copy of a shipped model's folder, a run folder of its own."""
    folder = tmp_path / "run"
    shutil.copytree(pretrained.resolve("pretrained:primitive/seed0"), folder)
    return folder


class TrainedStandIn:
    """A policy with a training run (its ``run_dirs``, as a trained agent has) that drives straight on and
    records, at each call, how many lines its run's ledger holds; ``stop`` interrupts it at its first call."""

    def __init__(self, run_dir, stop=False):
        self.run_dirs, self.stop, self.ledger_lines = [run_dir], stop, []

    def __call__(self, obs, infos, rng):
        self.ledger_lines.append(len(ledger.test_reads(self.run_dirs[0])))
        if self.stop:
            raise KeyboardInterrupt
        return np.zeros(len(obs), dtype=np.int64)


# ---- 3 and 19. every test reading has its ledger line, and seed ranges stay in their split -------------
@pytest.mark.parametrize("split, seed, episodes, refused, into", [
    # from below every split into the test split
    ("test", 9_998, 3, "--seed 9998 is not a seed of the test split (it lies below every split)",
     "run into the test split"),
    ("test", 999_999, 2, "past the end of the test split (env seeds 10,000..999,999, then the training split)",
     "past the end of the test split"),
    ("validation", 2_999_999, 2, "past the end of the validation split (env seeds 2,000,000..2,999,999, then the "
     "selection split)", "past the end of the validation split"),
])
def test_a_seed_range_that_leaves_its_split_is_refused(capsys, split, seed, episodes, refused, into):
    argv = ["evaluate", "--policy", "p1", "--split", split, "--seed", str(seed), "--episodes", str(episodes), *QUICK]
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert refused in line, line
    with pytest.raises(ValueError, match=into):
        run_episodes(SCRIPTED_POLICIES["no-action"], episodes, seed=seed, config=CONFIG, progress=False)


def test_a_seed_below_every_split_is_refused_naming_the_allowed_ranges(capsys):
    assert main(["evaluate", "--policy", "p1", "--seed", "5", "--episodes", "2", *QUICK]) == 2
    line = _one_error_line(capsys)
    assert "--seed 5" in line and "2,000,000..2,999,999" in line and "10,000..999,999" in line, line


def test_explain_defaults_to_the_validation_split():
    from advdrive.media.explain import explain

    assert inspect.signature(explain).parameters["seed"].default == seeds.VALIDATION.base


def test_a_test_evaluation_writes_its_ledger_line_before_the_first_episode_even_if_interrupted(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    policy = TrainedStandIn(folder, stop=True)
    with pytest.raises(KeyboardInterrupt):
        run_episodes(policy, 3, seed=seeds.TEST.base, num_envs=1, config=CONFIG, progress=False)
    assert policy.ledger_lines == [1]
    [line] = ledger.test_reads(folder)
    assert line["episodes"] == 3 and line["first_seed"] == seeds.TEST.base


def test_variants_of_one_run_driven_in_one_pass_note_one_reading_per_run(tmp_path):
    """A lab rule at several margins drives one model as several policies in one pass (switch_margin.py wrote
    a line per margin): the run read those episodes once, and its ledger says so once; each other run once."""
    from advdrive.evaluate.evaluation import claim_read_once, note_test_reads

    one, other = tmp_path / "one", tmp_path / "other"
    one.mkdir(), other.mkdir()
    variants = [TrainedStandIn(one), TrainedStandIn(one / ".." / "one"), TrainedStandIn(other), TrainedStandIn(one)]
    note_test_reads(variants, 5, seeds.TEST.base, "test episodes")
    assert [len(ledger.test_reads(folder)) for folder in (one, other)] == [1, 1]
    claim_read_once(variants, 5, seeds.CONFIRMATION.base, "confirmation episodes")  # not refused as a second read
    assert [len(ledger.reads(folder, "confirmation")) for folder in (one, other)] == [1, 1]


def test_a_test_evaluation_of_a_run_whose_ledger_cannot_be_written_fails_before_any_episode(tmp_path, run, capsys):
    folder = tmp_path / "read-only"
    (folder / ledger.LEDGER_FILE).mkdir(parents=True)  # the ledger cannot be written (as root, chmod would not do)
    policy = TrainedStandIn(folder)
    with pytest.raises(OSError, match=ledger.LEDGER_FILE):
        run_episodes(policy, 3, seed=seeds.TEST.base, num_envs=1, config=CONFIG, progress=False)
    assert policy.ledger_lines == []  # no episode was read
    (run / ledger.LEDGER_FILE).unlink()
    (run / ledger.LEDGER_FILE).mkdir()
    assert main(["evaluate", "--policy", "primitive", "--checkpoint", str(run), "--split", "test",
                 "--episodes", "2", *QUICK]) == 1
    captured = capsys.readouterr()
    assert ledger.LEDGER_FILE in captured.err and "| collision |" not in captured.out


def test_traces_and_recordings_of_the_test_split_write_a_ledger_line_before_the_first_episode(tmp_path):
    from advdrive.media.record import record
    from advdrive.media.rollout import run_traces

    folder = tmp_path / "run"
    folder.mkdir()
    policy = TrainedStandIn(folder)
    traces = list(run_traces(policy, CONFIG, 2, seed=seeds.TEST.base, num_envs=2))
    assert len(traces) == 2 and policy.ledger_lines[0] == 1
    record(policy, CONFIG, 1, tmp_path / "still.png", seed=seeds.TEST.base, height_px=240)
    lines = ledger.test_reads(folder)
    assert [line["first_seed"] for line in lines] == [seeds.TEST.base] * 2 and policy.ledger_lines[-1] == 2
    list(run_traces(policy, CONFIG, 1, seed=seeds.VALIDATION.base, num_envs=1))  # not the test split: no line
    assert len(ledger.test_reads(folder)) == 2


def test_record_on_the_test_split_writes_one_ledger_line(run, tmp_path):
    before = len(ledger.test_reads(run))
    assert main(["record", "--policy", "primitive", "--checkpoint", str(run), "--split", "test", "--height", "240",
                 "--out", str(tmp_path / "still.png"), "--set", "max_steps=30"]) == 0
    lines = ledger.test_reads(run)
    assert len(lines) == before + 1 and lines[-1]["what"] == "record" and lines[-1]["first_seed"] == 10_000


# ---- 8. shipped weights are checked against their checksum ----------------------------------------------
def test_every_shipped_model_matches_its_checksum():
    listed = json.loads((pretrained.PRETRAINED_DIR / pretrained.CHECKSUMS_FILE).read_text())
    assert sorted(listed) == sorted(f"{name}/{pretrained.MODEL_FILE}" for name in pretrained.names())
    assert listed == pretrained.checksums()
    for name in pretrained.names():
        pretrained.resolve(pretrained.PREFIX + name)  # no error


def test_altered_pretrained_weights_are_refused_naming_the_file(tmp_path, monkeypatch, capsys):
    shipped = tmp_path / "shipped"
    shutil.copytree(pretrained.resolve("pretrained:primitive/seed0"), shipped / "primitive" / "seed0")
    if (pretrained.PRETRAINED_DIR / "checksums.json").is_file():
        shutil.copyfile(pretrained.PRETRAINED_DIR / "checksums.json", shipped / "checksums.json")
    weights = shipped / "primitive" / "seed0" / "selected.safetensors"
    data = bytearray(weights.read_bytes())
    data[-3] ^= 0x01  # one bit of one weight
    weights.write_bytes(bytes(data))
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", shipped)
    with pytest.raises(ValueError, match=r"primitive/seed0/selected\.safetensors.*checksum"):
        pretrained.resolve("pretrained:primitive/seed0")
    with pytest.raises(ValueError, match="selected.safetensors"):
        GreedyAgent.from_checkpoint("pretrained:primitive/seed0")
    with pytest.raises(SystemExit) as stop:
        main(["evaluate", "--policy", "primitive", "--checkpoint", "pretrained:primitive/seed0", "--episodes", "1"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "selected.safetensors" in err and len(err.strip().splitlines()) == 1, err


# ---- 10. init_from substitutes {agent} and {seed} only ---------------------------------------------------
@pytest.mark.parametrize("bad", ["{0}", "{seed:>200000000}", "{", "runs/{agent}/}", "runs/{seed!r}", "{{agent}}",
                                 "runs/{name}"])
def test_init_from_with_braces_other_than_agent_and_seed_is_refused(tmp_path, capsys, bad):
    with pytest.raises(ValueError, match="init_from"):
        DQNConfig(init_from=bad)
    run = tmp_path / "run"
    assert main(["train", "--agent", "primitive", "--episodes", "2", "--out", str(run), "--hp",
                 f"init_from={bad}"]) == 2
    line = _one_error_line(capsys)
    assert "init_from" in line and "{agent}" in line and len(line) < 500, line
    assert not (run / "config.json").exists()


def test_init_from_names_agent_and_seed_by_plain_replacement():
    from advdrive.agents.config import init_source

    cfg = DQNConfig(agent="ours-p1", seed=3, init_from="runs/{agent}/seed{seed}/{agent}")
    assert init_source(cfg) == "runs/ours-p1/seed3/ours-p1"
    assert init_source(DQNConfig(init_from="pretrained:primitive/seed0")) == "pretrained:primitive/seed0"


# ---- 11. episode counts are bounded by what exists ---------------------------------------------------
def test_evaluation_episodes_are_capped_at_the_splits_size_and_training_episodes_at_a_sane_maximum(
        tmp_path, capsys, monkeypatch):
    import advdrive.evaluate.evaluation as evaluation
    import advdrive.media.record as recording

    with pytest.raises(ValueError, match="DQNConfig.episodes"):
        DQNConfig(episodes=10_000_001)
    assert DQNConfig(episodes=10_000_000).episodes == 10_000_000

    def refuse(*args, **kwargs):  # a cap that does not hold would run (or preallocate) a billion episodes
        raise AssertionError("the episodes ran")

    monkeypatch.setattr(evaluation, "run_episodes", refuse)
    monkeypatch.setattr(recording, "record", refuse)
    assert main(["evaluate", "--policy", "p1", "--episodes", "1000000000", *QUICK]) == 2
    assert "the validation split holds 1,000,000 episodes" in _one_error_line(capsys)
    assert main(["evaluate", "--policy", "p1", "--split", "test", "--episodes", "990001", *QUICK]) == 2
    assert "the test split holds 990,000 episodes" in _one_error_line(capsys)
    assert main(["record", "--policy", "p1", "--episodes", "1000001", "--out", str(tmp_path / "r.gif")]) == 2
    assert "1,000,000 episodes" in _one_error_line(capsys)
    assert main(["sweep", "--test-episodes", "1000001", "--out", str(tmp_path / "sweep")]) == 2
    assert "--test-episodes 1,000,001: the validation split holds 1,000,000 episodes" in _one_error_line(capsys)
    assert not (tmp_path / "sweep").exists()
    run = tmp_path / "run"
    assert main(["train", "--agent", "primitive", "--episodes", "1000000000", "--out", str(run)]) == 2
    assert "DQNConfig.episodes" in _one_error_line(capsys) and not run.exists()


# ---- 15. two writers of one file never share a temporary name ---------------------------------------------
def test_two_writers_of_one_file_at_once_each_get_their_own_temporary_file(tmp_path):
    target = tmp_path / "figure.png"
    names = []

    def inner(tmp):
        names.append(tmp.name)
        tmp.write_bytes(b"second")

    def outer(tmp):  # the second writer starts and finishes while the first is writing
        names.append(tmp.name)
        tmp.write_bytes(b"first")
        files.write_file_atomic(target, inner)

    files.write_file_atomic(target, outer)
    assert target.read_bytes() == b"first" and len(set(names)) == 2
    for name in names:  # the pattern a rerun removes (agents.checkpoint.remove_partial_checkpoints), same suffix
        assert fnmatch.fnmatch(name, ".*.tmp*") and name.startswith(".figure.png.") and name.endswith(".png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]
    assert target.stat().st_mode & 0o777 == 0o644
    with pytest.raises(RuntimeError):
        files.write_file_atomic(target, lambda tmp: (tmp.write_bytes(b"half"), (_ for _ in ()).throw(RuntimeError)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"] and target.read_bytes() == b"first"


# ---- 18. a path that is not UTF-8 is one line naming the option -------------------------------------------
def test_a_path_with_a_byte_that_is_not_utf8_is_one_line_naming_the_option(tmp_path, capsys):
    bad = str(tmp_path) + "/r\udcffun"  # how Python hands over the byte 0xff of a command line
    assert main(["train", "--agent", "primitive", "--episodes", "2", "--out", bad]) == 2
    line = _one_error_line(capsys)
    assert "--out" in line and "UTF-8" in line and "\\xff" in line, line
    assert list(tmp_path.iterdir()) == []
    assert main(["evaluate", "--policy", "p1", "--episodes", "1", "--out", bad + ".json", *QUICK]) == 2
    assert "--out" in _one_error_line(capsys)
    assert main(["claims", bad]) == 2  # not an option's value: the argument itself is named
    line = _one_error_line(capsys)
    assert "\\xff" in line and "UTF-8" in line, line


# ---- 30. no command's default seed lies outside every split ------------------------------------------------
def _subcommands(parser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name), sub
                yield from _subcommands(sub, (*prefix, name))


def test_every_commands_default_seed_lies_in_a_split():
    checked = []
    for name, sub in _subcommands(build_parser()):
        options = {a.dest: a for a in sub._actions}
        if "seed" not in options:
            continue
        checked.append(" ".join(name))
        if "split" in options:  # an env seed: episode 0's
            args = argparse.Namespace(split=options["split"].default, seed=options["seed"].default, reread=None,
                                      episodes=options["episodes"].default)
            env_seeds = [episode_seed(args)]
            assert seeds.split_of(env_seeds[0]) == "validation", name
        else:  # a training seed: its envs
            env_seeds = seeds.training_env_seeds(options["seed"].default, DQNConfig().num_envs)
        assert all(seeds.split_of(s) is not None for s in env_seeds), (name, env_seeds)
    assert {"evaluate", "train", "record", "explain", "figures success-moments"} <= set(checked), checked
