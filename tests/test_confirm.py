"""``advdrive confirm``: the protocol file's validation, its family of tests, the refusal of a protocol that is not
committed as it is, and a tiny study end to end (each run reads its confirmation episodes once; a rerun trains and
reads nothing and writes the same confirmation.json; the analysis alone, from the cells' files, gives it too)."""

import copy
import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from advdrive.cli.main import main
from advdrive.core.ledger import reads
from advdrive.evaluate import crossed
from advdrive.experiment.confirm import (
    ProtocolError,
    _interval,
    committed_protocol,
    confirm,
    family,
    load_protocol,
    parse_protocol,
)

TINY_HP = ["buffer_size=2000", "learning_starts=200", "checkpoint_minutes=0.002"]
TINY = {
    "name": "tiny",
    "description": "the machinery on a tiny study",
    "recipes": [{"name": "small", "preset": "paper", "hp": TINY_HP, "set": ["max_steps=100"]}],
    "adversary_rates": [0.01],
    "training_seeds": [100, 101],
    "training_episodes": 50,
    "split": "confirmation",
    "episodes": 20,
    "agents": ["primitive", "ours-p1"],
    "planners": ["p3"],
    "claims": {"1": {"measures": ["training collision % over the first 50 episodes",
                                  "training collision % over all of training"]},
               "2": {"opponents": ["primitive", "p3"], "metrics": ["collision", "success"]}},
    "test": {"training": "welch", "held_out": "crossed bootstrap"},
    "correction": "holm",
    "alpha": 0.05,
    "decision_rule": "a claim is confirmed where its Holm-adjusted p < 0.05 in the claimed direction",
}
RUNS = [f"{agent}/p0.01/seed{seed}" for agent in ("primitive", "ours-p1") for seed in (100, 101)]


def git(repo, *args):
    return subprocess.run(["git", "-c", "user.name=test", "-c", "user.email=test@example.org", *args], cwd=repo,
                          check=True, capture_output=True, text=True)


def committed(tmp_path, protocol=TINY, name="tiny.json"):
    """``protocol`` written to ``protocols/NAME`` of a fresh git repository and committed there."""
    repo = tmp_path / "repo"
    (repo / "protocols").mkdir(parents=True, exist_ok=True)
    if not (repo / ".git").exists():
        git(repo, "init", "-q", ".")
    path = repo / "protocols" / name
    path.write_text(json.dumps(protocol, indent=2) + "\n")
    git(repo, "add", f"protocols/{name}")
    git(repo, "commit", "-qm", "the protocol")
    return path


def changed(**changes):
    out = copy.deepcopy(TINY)
    for key, value in changes.items():
        if value is None:
            del out[key]
        else:
            out[key] = value
    return out


def recipe(**changes):
    return changed(recipes=[{**TINY["recipes"][0], **changes}])


@pytest.mark.parametrize("protocol, message", [
    (changed(seedz=[1]), "seedz: unknown key; the keys are name, recipes"),
    (changed(alpha=None), "alpha: missing"),
    (changed(split="test"), "split: must be 'confirmation'"),
    (changed(name="a/b"), "name: a name of letters"),
    (changed(agents=["ours-p9"]), "agents: 'ours-p9' is not one of primitive, ours-p1, ours-p3"),
    (changed(agents=["primitive"]), "agents: names no agent with options"),
    (changed(planners=["p4"]), "planners: 'p4' is not one of p1, p2, p3"),
    (changed(training_seeds=[100, 100]), "training_seeds: seed 100 is named twice"),
    (changed(training_seeds=[1000]), "training_seeds: seed must be in 0..999"),
    (changed(training_seeds="100-109"), "training_seeds: a non-empty JSON list is expected"),
    (changed(training_seeds=[100, True]), "training_seeds: an explicit list of whole numbers"),
    (changed(training_episodes=0), "training_episodes: a whole number in 1.."),
    (changed(episodes=2_000_000), "episodes: a whole number in 1..1,000,000"),
    (changed(adversary_rates=[0.01, 0.01]), "adversary_rates: 0.01 is named twice"),
    (changed(adversary_rates=[2]), "adversary_rates: adversary lane-change probabilities in [0, 1]"),
    (recipe(preset="fast"), "recipes[0].preset: 'fast' is not one of paper, tuned"),
    (recipe(hp=["batchsize=3"]), "recipes[0].hp: "),
    (recipe(hp=["ours-p3:option_prior=1"]), "recipes[0].hp: ours-p3:KEY=VALUE: the protocol trains no ours-p3"),
    (recipe(hp=["episodes=10"]), "recipes[0].hp: episodes come from the protocol"),
    (recipe(set=["adversary_lane_change_prob=0.1"]), "recipes[0].set: the adversary probability comes from "
                                                     "adversary_rates"),
    (recipe(set=["n_lanes=x"]), "recipes[0].set: "),
    (recipe(seeds=[1]), "recipes[0].seeds: unknown key; a recipe's keys are name, preset, hp, set, adversary_rates"),
    (recipe(adversary_rates=[0.02]), "recipes[0].adversary_rates: some of the protocol's adversary_rates (0.01)"),
    (recipe(adversary_rates=[]), "recipes[0].adversary_rates: a non-empty JSON list is expected"),
    (changed(adversary_rates=[0.01, 0], recipes=[{**TINY["recipes"][0], "adversary_rates": [0.01]}]),
     "adversary_rates: no recipe runs at 0"),
    (changed(recipes=[TINY["recipes"][0], TINY["recipes"][0]]), "recipes: two recipes are named 'small'"),
    (changed(claims={"3": {}}), "claims: an object with claim \"1\""),
    (changed(claims={"1": {"measures": ["training reward"]}}, test={"training": "welch"}),
     "claims.1.measures: 'training reward' is not a measure"),
    (changed(claims={"1": {"measures": ["training collision % over the first 75 episodes"]}},
             test={"training": "welch"}), "N must be a multiple of 50"),
    (changed(agents=["ours-p1"]), "claims.1: compares each agent with options with primitive"),
    (changed(training_episodes=30, claims={"1": {"measures": ["training collision % over all of training"]}},
             test={"training": "welch"}), "claims.1: measures training curves in blocks of 50 episodes"),
    (changed(claims={"2": {"opponents": ["p2"], "metrics": ["collision"]}}, test={"held_out": "crossed bootstrap"}),
     "claims.2.opponents: 'p2' is not one of primitive, p3"),
    (changed(claims={"2": {"opponents": ["p3"], "metrics": ["speed"]}}, test={"held_out": "crossed bootstrap"}),
     "claims.2.metrics: 'speed' is not one of collision, success"),
    (changed(test={"held_out": "welch", "training": "welch"}), "test.held_out: must be one of 'crossed bootstrap'"),
    (changed(test={"held_out": "crossed bootstrap"}), "test: an object {\"training\": 'welch', \"held_out\""),
    (changed(correction="bonferroni"), "correction: must be one of holm"),
    (changed(alpha=0), "alpha: a number between 0 and 1"),
    (changed(decision_rule=" "), "decision_rule: a text is expected"),
])
def test_a_bad_protocol_is_refused_naming_the_key_and_what_is_allowed(protocol, message):
    with pytest.raises(ProtocolError) as err:
        parse_protocol(protocol, "p.json")
    assert message in str(err.value)
    assert str(err.value).startswith("protocol p.json: ")


def test_the_tiny_protocol_is_valid_and_a_file_that_is_not_json_is_refused(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps(TINY))
    protocol = load_protocol(path)
    assert protocol.ours == ("ours-p1",) and protocol.first_seed == 6_000_000
    path.write_text("{not json")
    with pytest.raises(ProtocolError, match="not JSON"):
        load_protocol(path)


def test_the_family_of_two_recipes_at_two_rates_in_order_with_stable_ids():
    protocol = parse_protocol(changed(
        recipes=[{"name": "tuned", "preset": "tuned"}, {"name": "trust", "preset": "single-step-trust"}],
        adversary_rates=[0.01, 0.02], agents=["primitive", "ours-p1", "ours-p3"], planners=["p1", "p3"],
        claims={"1": TINY["claims"]["1"],
                "2": {"opponents": ["primitive", "p1", "p3"], "metrics": ["collision", "success"]}}))
    tests = family(protocol)
    per_cell = 2 * (2 + 3 * 2)  # two agents with options x (two measures + three opponents x two metrics)
    assert len(tests) == 2 * 2 * per_cell == 64
    assert len({t.id for t in tests}) == len(tests)
    assert [t.id for t in tests[:3]] == ["tuned/p0.01/claim1/ours-p1-vs-primitive/training-collision-first50",
                                         "tuned/p0.01/claim1/ours-p1-vs-primitive/training-collision-all",
                                         "tuned/p0.01/claim1/ours-p3-vs-primitive/training-collision-first50"]
    assert tests[4].id == "tuned/p0.01/claim2/ours-p1-vs-primitive/collision"
    assert tests[-1].id == "trust/p0.02/claim2/ours-p3-vs-p3/success"
    assert [t.cell for t in tests[::per_cell]] == ["tuned-p0.01", "tuned-p0.02", "trust-p0.01", "trust-p0.02"]
    assert {(t.test, t.better) for t in tests if t.claim == 1} == {("welch", -1)}
    assert {(t.outcome, t.better) for t in tests if t.claim == 2} == {("collision", -1), ("success", 1)}
    assert [t.id for t in family(protocol)] == [t.id for t in tests]  # the same ids every time


def test_a_recipe_may_run_at_some_of_the_rates_only():
    """The 16 ms learner that is best at one adversary rate and another that is best at the other: each recipe
    names its rates, and the family, the cells and the plan hold those cells alone, in order."""
    from advdrive.experiment.confirm import plan

    protocol = parse_protocol(changed(
        recipes=[{"name": "tuned", "preset": "tuned"},
                 {"name": "i1", "preset": "single-step", "adversary_rates": [0.01]},
                 {"name": "i1-trust", "preset": "single-step-trust", "adversary_rates": [0]}],
        adversary_rates=[0.01, 0]))
    assert [(r.name, rate) for r, rate in protocol.cells()] == [("tuned", 0.01), ("tuned", 0.0), ("i1", 0.01),
                                                                ("i1-trust", 0.0)]
    per_cell = 1 * (2 + 2 * 2)
    assert [t.cell for t in family(protocol)][::per_cell] == ["tuned-p0.01", "tuned-p0", "i1-p0.01", "i1-trust-p0"]
    assert "4 cell(s) (tuned-p0.01, tuned-p0, i1-p0.01, i1-trust-p0); 16 training runs" in plan(protocol)
    assert protocol.recipes[1].to_dict()["adversary_rates"] == [0.01]
    assert "adversary_rates" not in protocol.recipes[0].to_dict()  # a recipe at every rate: as before


def test_a_protocol_not_committed_as_it_is_is_refused_before_any_work(tmp_path):
    loose = tmp_path / "loose.json"
    loose.write_text(json.dumps(TINY))
    with pytest.raises(ValueError, match="not committed as it is .it is not in a git repository.: a confirmatory "
                                         "study's protocol is committed before its first run"):
        committed_protocol(loose)
    path = committed(tmp_path)
    record = committed_protocol(path)
    assert record["path"] == "protocols/tiny.json" and len(record["commit"]) == 40
    assert record["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    untracked = path.with_name("other.json")
    untracked.write_text(json.dumps(TINY))
    with pytest.raises(ValueError, match="protocols/other.json is not committed as it is .git does not track it."):
        committed_protocol(untracked)
    path.write_text(json.dumps(changed(alpha=0.01)))
    for run in (lambda: committed_protocol(path), lambda: confirm(path, runs=tmp_path / "runs", out=tmp_path / "out")):
        with pytest.raises(ValueError, match="protocols/tiny.json is not committed as it is .it differs from the last "
                                             "commit."):
            run()
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()
    git(path.parent, "add", "tiny.json")  # staged is not committed either
    with pytest.raises(ValueError, match="differs from the last commit"):
        committed_protocol(path)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("confirm")
    path = committed(tmp)
    out, runs = tmp / "out", tmp / "runs"
    args = ["confirm", str(path), "--runs", str(runs), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(args) == 0
    return path, out, runs, args


def test_each_run_reads_its_confirmation_episodes_once_and_the_cell_keeps_the_outcome_matrices(study):
    path, out, runs, _ = study
    for run in RUNS:
        lines = reads(runs / "small" / "runs" / run)
        assert len(lines) == 1 and lines[0]["split"] == "confirmation" and lines[0]["first_seed"] == 6_000_000
        assert lines[0]["episodes"] == 20
    cell = json.loads((out / "small-p0.01" / "cell.json").read_text())
    assert cell["protocol"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert cell["protocol"]["path"] == "protocols/tiny.json"
    for agent in ("primitive", "ours-p1"):
        assert [r["seed"] for r in cell["agents"][agent]["runs"]] == [100, 101]
        for r in cell["agents"][agent]["runs"]:
            assert len(r["outcomes"]) == 20 and set(r["outcomes"]) <= set("csxt")
            assert len(r["training_collision"]) == 1 and len(r["confirmation_reads"]) == 1
    assert len(cell["planners"]["p3"]["outcomes"]) == 20
    committed = ["cell.json", "confirmation.json", "confirmation.md", "figure2.png", "small-p0.01"]
    assert sorted(p.name for p in out.rglob("*")) == committed  # no checkpoint: only what is committed
    assert sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) < 100_000


def test_the_analysis_holds_every_test_of_the_family_with_holm_and_the_verdicts(study):
    path, out, _, _ = study
    found = json.loads((out / "confirmation.json").read_text())
    protocol = load_protocol(path)
    assert [t["id"] for t in found["tests"]] == [t.id for t in family(protocol)]
    assert found["family"] == 6 and found["protocol"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    for t in found["tests"]:
        assert t["verdict"] in ("confirmed", "reversed", "not confirmed")
        if t["p"] is not None:
            assert t["p_adjusted"] >= t["p"]
        assert t["test_name"].startswith("Welch" if t["claim"] == 1 else "two-way (pigeonhole) bootstrap")
    md = (out / "confirmation.md").read_text().splitlines()
    assert md[0] == "# Confirmatory study `tiny`"
    assert md[2].startswith(f"Protocol `protocols/tiny.json`, sha256 `{found['protocol']['sha256']}`")
    assert md[4].startswith("| recipe | rate | claim | comparison | metric | ours [95%] | other [95%] | difference")
    assert len([line for line in md if line.startswith("| small |")]) == 6


def test_table_1_of_each_cell_counts_the_outcomes_beside_the_paper_s_figures(study):
    """Each method's rate is its share of the cell's outcome letters (over seeds and episodes); the paper's
    Table 1 figure stands beside it at the paper's adversary rate; the curves' figure is a PNG."""
    _, out, _, _ = study
    found = json.loads((out / "confirmation.json").read_text())
    cell = json.loads((out / "small-p0.01" / "cell.json").read_text())
    rows = {r["method"]: r for r in found["table1"]}
    assert list(rows) == ["primitive", "ours-p1", "p3"]
    for agent in ("primitive", "ours-p1"):
        letters = "".join(run["outcomes"] for run in cell["agents"][agent]["runs"])
        assert rows[agent]["collision"]["mean"] == pytest.approx(100 * letters.count("c") / len(letters))
        assert rows[agent]["success"]["mean"] == pytest.approx(100 * letters.count("s") / len(letters))
        assert rows[agent]["collision"]["seeds"] == 2 and rows[agent]["collision"]["episodes"] == 20
    planner = cell["planners"]["p3"]["outcomes"]
    assert rows["p3"]["success"]["mean"] == pytest.approx(100 * planner.count("s") / 20)
    assert rows["p3"]["paper"] == {"collision": 9.9, "success": 71.7}
    assert rows["ours-p1"]["paper"] == {"collision": 2.1, "success": 85.0}
    assert all(r["decision_ms"] == 16 and r["cell"] == "small-p0.01" for r in rows.values())
    for r in rows.values():
        for side in (r["collision"], r["success"]):
            assert 0.0 <= side["low"] <= side["mean"] <= side["high"] <= 100.0
    md = (out / "confirmation.md").read_text()
    assert "| small-p0.01 | 0.01 | 16 ms | ours-p1 | " in md and "| 2.1 | " in md and "[figure2.png](figure2.png)" in md
    assert (out / "figure2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_rate_with_every_outcome_alike_gets_the_exact_interval_not_a_zero_width_one():
    """No collision in 10 x 1,000 episodes: the bootstrap has nothing to resample, the exact bound is 0.037%
    (1 - 0.025 ** (1 / 10,000)), printed as such, not rounded to 0.0; all successes of a planner likewise."""
    none = crossed.rate(np.zeros((10, 1000)))
    assert (none["mean"], none["low"]) == (0.0, 0.0)
    assert none["high"] == pytest.approx(100 * (1 - 0.025 ** (1 / 10_000)), rel=1e-6)
    assert _interval(none) == "0.0 [0.0, 0.037]"
    every = crossed.rate(np.ones(1000))
    assert every["high"] == 100.0 and every["low"] == pytest.approx(100 * 0.025 ** (1 / 1000), rel=1e-6)
    assert _interval(every) == "100.0 [99.6, 100.0]"
    assert _interval(crossed.rate(np.ones((10, 1000)))) == "100.0 [99.963, 100.0]"
    mixed = crossed.rate(np.eye(10, 1000))  # 10 collisions: the bootstrap's own interval
    assert mixed["mean"] == pytest.approx(0.1) and mixed["low"] < 0.1 < mixed["high"] < 0.3


def test_a_rerun_trains_and_reads_nothing_and_gives_the_same_confirmation(study):
    _, out, runs, args = study
    before = {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file() and p.name != ".advdrive.lock"}
    result = (out / "confirmation.json").read_bytes()
    assert main(args) == 0
    after = {p: p.stat().st_mtime_ns for p in runs.rglob("*") if p.is_file() and p.name != ".advdrive.lock"}
    assert after == before  # no checkpoint, result or ledger line written
    assert all(len(reads(runs / "small" / "runs" / run)) == 1 for run in RUNS)
    assert (out / "confirmation.json").read_bytes() == result


def test_the_analysis_alone_from_the_cells_files_gives_the_same_output(study, tmp_path):
    path, out, runs, _ = study
    alone = tmp_path / "out"
    shutil.copytree(out, alone)
    for name in ("confirmation.json", "confirmation.md"):
        (alone / name).unlink()
    assert main(["confirm", str(path), "--out", str(alone), "--runs", str(tmp_path / "no-runs"),
                 "--analyse-only"]) == 0
    assert not (tmp_path / "no-runs").exists()
    for name in ("confirmation.json", "confirmation.md"):
        assert (alone / name).read_bytes() == (out / name).read_bytes()


def test_claims_of_a_protocol_file_is_its_family_from_the_cells_files(study, tmp_path, capsys):
    """``advdrive claims PROTOCOL`` reads the protocol and tests its pre-registered family from the committed
    cell files alone, as ``confirm --analyse-only`` does, the same bytes."""
    path, out, _, _ = study
    alone = tmp_path / "claims-out"
    shutil.copytree(out, alone)
    for name in ("confirmation.json", "confirmation.md"):
        (alone / name).unlink()
    capsys.readouterr()
    assert main(["claims", str(path), "--out", str(alone)]) == 0
    assert "# Confirmatory study `tiny`" in capsys.readouterr().out
    for name in ("confirmation.json", "confirmation.md"):
        assert (alone / name).read_bytes() == (out / name).read_bytes()
    assert main(["claims", str(path), "--against", str(out)]) == 2  # a protocol's claims are its family


def test_a_cell_lost_after_its_reading_is_never_read_again(study, tmp_path, capsys):
    """The cell's file and one run's result gone (a reading interrupted before its result was kept): the rerun
    retrains nothing, and the reading is refused, since the run's ledger holds it already."""
    path, out, runs, _ = study
    copy_out, copy_runs = tmp_path / "out", tmp_path / "runs"
    shutil.copytree(out, copy_out)
    shutil.copytree(runs, copy_runs, ignore=shutil.ignore_patterns(".advdrive.lock"))
    (copy_out / "small-p0.01" / "cell.json").unlink()
    (copy_runs / "small" / "results" / "ours-p1" / "p0.01" / "seed100.json").unlink()
    capsys.readouterr()
    assert main(["confirm", str(path), "--out", str(copy_out), "--runs", str(copy_runs), "--workers", "1",
                 "--no-progress"]) == 1
    assert "has read the confirmation split already" in capsys.readouterr().err
    assert len(reads(copy_runs / "small" / "runs" / "ours-p1" / "p0.01" / "seed100")) == 1
    assert not (copy_out / "small-p0.01" / "cell.json").exists()


def test_a_cell_made_under_another_protocol_is_refused(study, tmp_path):
    path, out, _, _ = study
    copy_out = tmp_path / "out"
    shutil.copytree(out, copy_out)
    other = committed(tmp_path, changed(alpha=0.01), "tiny.json")
    with pytest.raises(ValueError, match="was made under protocol protocols/tiny.json sha256"):
        confirm(other, out=copy_out, analyse_only=True)


def test_a_cell_file_lost_after_its_jobs_finished_is_written_again_from_their_results_without_a_reading(study,
                                                                                                        tmp_path):
    path, out, runs, _ = study
    copy_out, copy_runs = tmp_path / "out", tmp_path / "runs"
    shutil.copytree(out, copy_out)
    shutil.copytree(runs, copy_runs, ignore=shutil.ignore_patterns(".advdrive.lock"))
    (copy_out / "small-p0.01" / "cell.json").unlink()
    assert main(["confirm", str(path), "--out", str(copy_out), "--runs", str(copy_runs), "--workers", "1",
                 "--no-progress"]) == 0
    assert all(len(reads(copy_runs / "small" / "runs" / run)) == 1 for run in RUNS)
    for name in ("small-p0.01/cell.json", "confirmation.json"):
        assert (copy_out / name).read_bytes() == (out / name).read_bytes()


def test_the_committed_study_rebuilds_from_its_cells_alone(tmp_path):
    """The answer on the README comes from ``results/confirm/issue36``: its analysis, run again from the committed
    cell files alone (as ``make run`` does), gives every test, verdict and Table 1 figure of the committed
    ``confirmation.json`` and the same ``confirmation.md``. The protocol's commit is looked up in git, which a
    shallow clone may not hold, so that one line is set aside."""
    root = Path(__file__).resolve().parents[1]
    committed = root / "results" / "confirm" / "issue36"
    again = tmp_path / "issue36"
    shutil.copytree(committed, again)
    for name in ("confirmation.json", "confirmation.md", "figure2.png"):
        (again / name).unlink()
    assert main(["claims", str(root / "protocols" / "issue36.json"), "--out", str(again)]) == 0
    before, after = (json.loads((d / "confirmation.json").read_text()) for d in (committed, again))
    for key in ("tests", "table1", "verdicts", "cells", "decision_rule"):
        assert after[key] == before[key], key
    assert after["verdicts"] == {"confirmed": 30, "reversed": 6, "not confirmed": 64}

    def body(d):
        return [line for line in (d / "confirmation.md").read_text().splitlines() if not line.startswith("Protocol ")]
    assert body(again) == body(committed)
    assert (again / "figure2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
