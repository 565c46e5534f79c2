"""Issue 37 (#12): a study script given a bad argument (a missing file or folder, a file that is not JSON, a bad
list, a negative count, an unknown name) says what is wrong in one line and exits with status 2, before any work,
instead of a traceback. Each script runs in this process (runpy, as ``python SCRIPT ARGS`` runs it), in a scratch
folder, so that nothing of the repository is read or written; one case also runs as its own process."""

import runpy
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).parent.parent / "scripts"
OUT = ["--out", "{tmp}/out.json"]
# learner_ablation off the repository, and tiny should a bad argument get through
ISOLATED = ["--runs", "{tmp}/runs", "--out", "{tmp}/out", "--kept", "{tmp}/kept", "--methods", "p1", "--episodes", "1",
            "--test-episodes", "1"]

# (script, arguments, what the one line must name); {tmp} is the scratch folder, {bad} a file that is not JSON,
# {bad_dir} a folder of such files named as the script reads them.
CASES = [
    ("action_gap_table.py", ["{tmp}/missing"], "missing"),
    ("action_gap_table.py", ["{bad_dir}"], "arm-primitive-seed0.json"),
    ("action_gap_table.py", ["{tmp}", "extra"], "unrecognized arguments"),
    ("causes_table.py", ["no-equals-sign"], "NAME=GLOB"),
    ("causes_table.py", ["a={bad_dir}/*.json"], "arm-primitive-seed0.json"),
    ("collision_causes.py", ["--policy", "p1", "--episodes", "-3"], "--episodes"),
    ("collision_causes.py", ["--policy", "nosuch"], "nosuch"),
    ("collision_causes.py", ["--policy", "primitive", "--checkpoint", "{tmp}/missing"], "missing"),
    ("collision_causes.py", ["--policy", "p1", "--set", "nosuch=1"], "nosuch"),
    ("collision_causes.py", ["--policy", "p1", "--seed", "-1"], "--seed"),
    ("delegation.py", ["{tmp}/missing"], "missing"),
    ("delegation.py", ["{tmp}", "--under", "-1"], "--under"),
    ("early_training.py", ["{tmp}/missing"], "missing"),
    ("early_training.py", ["{tmp}", "--episodes", "-1"], "--episodes"),
    ("early_training.py", ["{tmp}", "--compare", "no-colon"], "--compare"),
    ("early_training.py", ["{tmp}", "--prob", "2"], "--prob"),
    ("ensemble_eval.py", ["{tmp}/one"], "at least 2"),
    ("ensemble_eval.py", ["{tmp}/a", "{tmp}/b"], "a"),
    ("ensemble_eval.py", ["{tmp}/a", "{tmp}/b", "--episodes", "0"], "--episodes"),
    ("failure_strips.py", ["--policy", "p1", "--out", "{tmp}/x.png", "--episodes", "-1"], "--episodes"),
    ("failure_strips.py", ["--policy", "nosuch", "--out", "{tmp}/x.png"], "nosuch"),
    ("interval_axis.py", ["--summary", "{tmp}/missing.json", "--out", "{tmp}/a.png"], "missing.json"),
    ("interval_axis.py", ["--summary", "{bad}", "--out", "{tmp}/a.png"], "bad.json"),
    ("interval_axis.py", ["--arms", "nosuch", "--out", "{tmp}/a.png"], "nosuch"),
    ("interval_transfer.py", OUT, "either"),
    ("interval_transfer.py", ["--saved", "{tmp}/missing.json", *OUT], "missing.json"),
    ("interval_transfer.py", ["--saved", "{bad}", *OUT], "bad.json"),
    ("interval_transfer.py", ["{tmp}/run", "--intervals", "8,x", *OUT], "--intervals"),
    ("interval_transfer.py", ["{tmp}/run", "--intervals", "0", *OUT], "--intervals"),
    ("interval_transfer.py", ["{tmp}/run", "--episodes", "-2", *OUT], "--episodes"),
    ("learner_ablation.py", [*ISOLATED, "--seeds", "-1"], "--seeds"),
    ("learner_ablation.py", [*ISOLATED, "--probs", "0,x"], "--probs"),
    ("learner_ablation.py", [*ISOLATED, "--arms", "nosuch"], "nosuch"),
    ("learner_ablation.py", [*ISOLATED, "--workers", "0"], "--workers"),
    ("learner_ablation.py", ["--restate", "--out", "{tmp}/missing"], "missing"),
    ("policy_churn.py", ["{tmp}/missing"], "missing"),
    ("policy_churn.py", ["{tmp}/missing", "--rounds", "-1"], "--rounds"),
    ("q_vs_returns.py", ["{tmp}/missing"], "missing"),
    ("q_vs_returns.py", ["{tmp}/missing", "--episodes", "0"], "--episodes"),
    ("relspeed.py", ["{tmp}/a", "{tmp}/b"], "--out"),
    ("relspeed.py", ["{tmp}/a", "{tmp}/b", "--out", "{tmp}/o"], "a: no results"),
    ("restate_sweep_summary.py", [], "SWEEP_DIR"),
    ("restate_sweep_summary.py", ["{tmp}/missing"], "missing"),
    ("restate_sweep_summary.py", ["{bad_sweep}"], "summary.json"),
    ("switch_margin.py", ["{tmp}/missing", *OUT], "missing"),
    ("switch_margin.py", ["{tmp}/run", "--margins", "0,x", *OUT], "--margins"),
    ("switch_margin.py", ["{tmp}/run", "--margins", "1,2", *OUT], "--margins"),
    ("switch_margin.py", ["{tmp}/run", "--episodes", "-1", *OUT], "--episodes"),
    ("switch_margin.py", ["{tmp}/run", "--against", "{tmp}/missing.json", *OUT], "missing.json"),
    # an --out that cannot be written is refused before any episode is read (issue 37, item 3)
    ("switch_margin.py", ["{tmp}/run", "--split", "test", "--out", "{bad}/out.json"], "bad.json is a file"),
    ("failure_strips.py", ["--policy", "p1", "--out", "{bad}/x.png"], "bad.json is a file"),
    ("q_vs_returns.py", ["{tmp}/run", "--out", "{bad}/q.json"], "bad.json is a file"),
]


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """The scratch folder, as the working directory, with its not-JSON files; the substitutions of CASES."""
    (tmp_path / "bad.json").write_text("not json\n")
    (tmp_path / "bad_dir").mkdir()
    (tmp_path / "bad_dir" / "arm-primitive-seed0.json").write_text("{garbled")
    (tmp_path / "bad_sweep").mkdir()
    (tmp_path / "bad_sweep" / "summary.json").write_text("{garbled")
    monkeypatch.chdir(tmp_path)
    return {"tmp": str(tmp_path), "bad": str(tmp_path / "bad.json"), "bad_dir": str(tmp_path / "bad_dir"),
            "bad_sweep": str(tmp_path / "bad_sweep")}


def _one_line(err: str, script: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"{script}: error: "), lines[0]
    return lines[0]


def test_every_study_script_that_takes_arguments_is_probed():
    probed = {script for script, _, _ in CASES}
    assert probed == {p.name for p in SCRIPTS.glob("*.py")}


@pytest.mark.parametrize(("script", "argv", "named"), CASES,
                         ids=[f"{s}:{' '.join(a)}" for s, a, _ in CASES])
def test_a_bad_argument_is_one_line_and_exit_2(script, argv, named, scratch, monkeypatch, capsys):
    args = [a.format(**scratch) for a in argv]
    monkeypatch.setattr(sys, "argv", [str(SCRIPTS / script), *args])
    with pytest.raises(SystemExit) as stop:
        runpy.run_path(str(SCRIPTS / script), run_name="__main__")
    err = capsys.readouterr().err
    assert stop.value.code == 2, err
    assert named.format(**scratch) in _one_line(err, script)
    assert not (Path(scratch["tmp"]) / "out.json").exists() and not (Path(scratch["tmp"]) / "runs").exists()


def test_as_its_own_process_too(scratch):
    done = subprocess.run([sys.executable, str(SCRIPTS / "switch_margin.py"), "--margins", "0,x", "run", "--out",
                           "o.json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert "--margins" in _one_line(done.stderr, "switch_margin.py")
