"""The command line under generated input: every run succeeds or exits 2 with one line that names
what is wrong; never a traceback."""

import dataclasses

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from advdrive.agents import DQNConfig
from advdrive.cli import main
from advdrive.config import ScenarioConfig

NUMBERS = st.sampled_from(["0", "1", "2", "-1", "2.5", "abc", "", "1e15", "nan", "inf", "[1]", "true", "3"])
SCENARIO_KEYS = [f.name for f in dataclasses.fields(ScenarioConfig)] + ["n_lane", "max_step"]
DQN_KEYS = [f.name for f in dataclasses.fields(DQNConfig) if f.name != "scenario"] + ["batchsize"]


def _pairs(keys):
    return st.lists(st.tuples(st.sampled_from(keys), NUMBERS).map(lambda kv: f"{kv[0]}={kv[1]}"), max_size=2)


@st.composite
def command_lines(draw, out):
    command = draw(st.sampled_from(["simulate", "evaluate", "train"]))
    argv = [command, "--episodes", draw(st.sampled_from(["1", "2", "0", "-3", "x", "2.5"]))]
    if command == "simulate":
        argv += ["--policy", draw(st.sampled_from(["random", "always-right", "p1", "nobody"]))]
    elif command == "evaluate":
        argv += ["--policy", draw(st.sampled_from(["p1", "no-action", "primitive", "p1,p9", ""]))]
    else:
        argv += ["--agent", draw(st.sampled_from(["primitive", "ours-p1", "ours-p7"])), "--out", str(out)]
        argv += [a for pair in draw(_pairs(DQN_KEYS)) for a in ("--hp", pair)]
        argv += ["--hp", "buffer_size=500", "--hp", "learning_starts=20", "--hp", "num_envs=2"]
    if draw(st.booleans()):
        argv += ["--seed", draw(NUMBERS)]
    argv += [a for pair in draw(_pairs(SCENARIO_KEYS)) for a in ("--set", pair)]
    return argv + ["--set", "max_steps=60", "--set", "n_others=4", "--set", "n_adversaries=2"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_the_cli_answers_generated_input_with_success_or_one_clear_line(tmp_path_factory, capsys, data):
    argv = data.draw(command_lines(tmp_path_factory.mktemp("run") / "out"))
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's usage errors
        code = stop.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, err)
    if code == 2:
        lines = [line for line in err.strip().splitlines() if "it/s" not in line and "ep/s" not in line]
        assert len(lines) == 1 and "error:" in lines[0] and "Traceback" not in err, (argv, err)
