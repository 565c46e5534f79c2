"""A tiny ``reproduce`` run writes Table 1 (md, csv, json), Figure 2 and its curve data."""

import csv
import json

import matplotlib.image
import pytest

from advdrive.agents.policies import METHOD_ORDER
from advdrive.core.config import ScenarioConfig
from advdrive.experiment.reproduce import reproduce, run_dir_of
from advdrive.experiment.tables import Budget

SHORT = ScenarioConfig(max_steps=400)  # an untrained agent may dawdle: cap its episodes
TINY = Budget("tiny", 100, 20)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    # two workers: the jobs go through the sweep's pool of spawned processes
    table = reproduce(budget=Budget("tiny", 100, 20), out_dir=out, runs_dir=out / "runs", workers=2, scenario=SHORT,
                      progress=False)
    return out, table


def test_the_pool_trains_each_job_as_a_plain_call_does_and_files_its_result(tiny, tmp_path):
    from advdrive.agents import DQNConfig, read_log, train

    out, _ = tiny
    runs = out / "runs" / "tiny"
    assert len([p for p in runs.rglob("*.json") if "results" in p.parts]) == 3 + 3  # a result per job: reruns skip
    train(DQNConfig(agent="primitive", seed=0, episodes=100, scenario=SHORT), tmp_path / "alone", progress=False)
    run = runs / "runs" / "primitive" / "p0.01" / "seed0"  # the sweep's layout: SWEEP_DIR/runs/<id>/
    assert run_dir_of(out / "runs", TINY, "primitive", 0) == run
    assert read_log(run) == read_log(tmp_path / "alone")


def test_table1_files_hold_every_method_beside_the_paper(tiny):
    out, table = tiny
    md = (out / "table1.md").read_text()
    for method in METHOD_ORDER:
        assert f"| {method} |" in md
    assert "(2.1)" in md and "(85.0)" in md  # the paper's ours-p1 figures sit beside ours
    assert "no records" in md.splitlines()[[m for m in METHOD_ORDER].index("human") + 4]
    data = json.loads((out / "table1.json").read_text())
    assert set(data["methods"]) == {"ours-p1", "ours-p3", "primitive", "p1", "p2", "p3"}
    for row in data["methods"].values():
        assert row["episodes"] == 20
        assert 0.0 <= row["collision"]["low"] <= row["collision"]["rate"] <= row["collision"]["high"] <= 100.0
    assert "p1" in data["methods"]["ours-p1"]["chosen_actions"]
    rows = list(csv.DictReader(open(out / "table1.csv")))
    assert len(rows) == 6 * 5
    assert {r["metric"] for r in rows} == {"collision", "success", "speed", "safety", "timeout"}
    for row in data["methods"].values():  # the four outcomes cover every episode
        assert sum(row[o]["rate"] for o in ("collision", "success", "safety", "timeout")) == pytest.approx(100.0)
    evaluations = json.loads((out / "evaluations.json").read_text())
    assert len(evaluations["ours-p1"][0]["per_episode"]["outcome"]) == 20


def test_figure2_png_and_curve_csv(tiny):
    out, _ = tiny
    image = matplotlib.image.imread(out / "figure2.png")
    assert image.shape[:2] == (480, 1320)  # 11 x 4 inches at 120 dpi
    rows = list(csv.DictReader(open(out / "figure2.csv")))
    assert {(r["agent"], r["block"]) for r in rows} == {(a, b) for a in ("primitive", "ours-p1", "ours-p3")
                                                        for b in ("1", "2")}
    assert all(0.0 <= float(r["collision_rate"]) <= 1.0 for r in rows)


def test_rerun_resumes_finished_training(tiny):
    out, table = tiny
    checkpoints = sorted((out / "runs").rglob("*.safetensors"))
    before = {p: p.stat().st_mtime_ns for p in checkpoints}
    again = reproduce(budget=Budget("tiny", 100, 20), out_dir=out, runs_dir=out / "runs", workers=1, scenario=SHORT,
                      progress=False)
    assert again["methods"] == table["methods"]
    assert len(checkpoints) == 2 * 3 and {p: p.stat().st_mtime_ns for p in checkpoints} == before  # nothing retrained


class _NoJobs:
    """A backend that records the jobs it is given and runs none."""

    def __init__(self):
        self.given = []

    def describe(self):
        return "no jobs"

    def run(self, fn, jobs, on_progress=None):
        self.given += list(jobs)
        return iter(())

    def close(self):
        pass


def _in_the_old_layout(tiny_out, runs):
    """A copy of the tiny reproduce's runs with its agents' runs moved back to reproduce's layout before:
    ``<agent>-seed<S>/`` beside ``results/``."""
    import shutil

    from advdrive.agents import AGENTS

    shutil.copytree(tiny_out / "runs", runs)
    for agent in AGENTS:
        run_dir_of(runs, TINY, agent, 0).rename(runs / "tiny" / f"{agent}-seed0")
    shutil.rmtree(runs / "tiny" / "runs")  # only empty folders were left there
    return {f"{agent}-seed0": runs / "tiny" / f"{agent}-seed0" for agent in AGENTS}


def test_a_reproduce_in_the_old_layout_moves_its_runs_and_retrains_nothing(tiny, tmp_path):
    out, table = tiny
    runs = tmp_path / "runs"
    old = _in_the_old_layout(out, runs)
    files = {name: sorted(p.relative_to(run) for p in run.rglob("*") if p.is_file()) for name, run in old.items()}
    stamps = {name: {f: (old[name] / f).stat().st_mtime_ns for f in fs} for name, fs in files.items()}
    backend = _NoJobs()
    again = reproduce(budget=TINY, out_dir=tmp_path / "out", runs_dir=runs, scenario=SHORT, progress=False,
                      backend=backend)
    assert backend.given == []  # every job skipped: nothing trained or tested again
    assert not any(run.exists() for run in old.values())
    for name, fs in files.items():  # each run moved whole, untouched
        new = run_dir_of(runs, TINY, name.split("-seed")[0], 0)
        assert sorted(p.relative_to(new) for p in new.rglob("*") if p.is_file()) == fs
        assert {f: (new / f).stat().st_mtime_ns for f in fs} == stamps[name]
    written = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert written["methods"] == again["methods"] == table["methods"]
    assert written["test_reads"] == table["test_reads"] and set(written["test_reads"]) == set(old)
    assert (tmp_path / "out" / "evaluations.json").read_text() == (out / "evaluations.json").read_text()
    assert (tmp_path / "out" / "figure2.csv").read_text() == (out / "figure2.csv").read_text()


def test_a_run_in_both_layouts_is_refused_naming_both_and_nothing_moves(tiny, tmp_path):
    import shutil

    out, _ = tiny
    runs = tmp_path / "runs"
    old = _in_the_old_layout(out, runs)
    new = run_dir_of(runs, TINY, "ours-p3", 0)
    shutil.copytree(old["ours-p3-seed0"], new)
    backend = _NoJobs()
    with pytest.raises(ValueError, match="both hold the training run of ours-p3 seed 0") as refused:
        reproduce(budget=TINY, out_dir=tmp_path / "out", runs_dir=runs, scenario=SHORT, progress=False,
                  backend=backend)
    assert str(old["ours-p3-seed0"]) in str(refused.value) and str(new) in str(refused.value)
    assert backend.given == [] and all(run.is_dir() for run in old.values())  # nothing moved, nothing ran
    assert not (tmp_path / "out").exists()


def test_the_performance_profile_is_drawn_for_every_method(tiny):
    out, _ = tiny
    image = matplotlib.image.imread(out / "performance_profile.png")
    assert image.shape[:2] == (480, 1320)
    assert not (out / "sample_efficiency.png").exists()  # the paper's preset takes no snapshots


def test_sample_efficiency_reads_the_snapshots_scores_of_every_seed(tmp_path):
    from advdrive.evaluate.stats import sample_efficiency
    from advdrive.experiment.tables import sample_efficiency_figure, selection_curves

    def summary(scores):
        return {"candidates": [{"episodes": 500 * (i + 1), "score": s} for i, s in enumerate(scores)][::-1]}

    selections = {"ours-p1": [summary([10, 20, 30]), summary([12, 22, 32]), summary([14, 24])],
                  "primitive": [summary([5, 5, 5])]}
    curves = selection_curves(selections)
    episodes, scores = curves["ours-p1"]
    assert list(episodes) == [500, 1000] and scores.tolist() == [[10, 20], [12, 22], [14, 24]]  # cut to 2 in common
    bands = sample_efficiency({"ours-p1": scores})["ours-p1"]
    assert bands["iqm"].tolist() == [12, 22]  # the IQM of 3 seeds is their mean
    assert all(lo <= m <= hi for lo, m, hi in zip(bands["low"], bands["iqm"], bands["high"], strict=True))
    sample_efficiency_figure(curves, tmp_path / "se.png")
    assert matplotlib.image.imread(tmp_path / "se.png").shape[:2] == (480, 780)


def test_hp_overrides_reach_every_agent_and_train_in_their_own_folder(tmp_path):
    from advdrive.experiment.reproduce import reproduce_specs
    from advdrive.experiment.tables import learner_tag

    budget = TINY
    specs = reproduce_specs(budget, [0, 1], SHORT, "tuned", {"decision_interval": 1, "n_step": 24})
    learners = [s for s in specs if s.learns]
    assert len(learners) == 6 and {s.dqn_config().decision_interval for s in learners} == {1}
    assert {s.dqn_config().n_step for s in learners} == {24}
    assert {s.dqn_config().snapshot_every for s in learners} == {500}  # the rest of the tuned preset stays
    assert learner_tag("tuned", {}) == "tuned"
    tag = learner_tag("tuned", {"decision_interval": 1, "n_step": 24})
    assert tag.startswith("tuned+hp") and tag == learner_tag("tuned", {"n_step": 24, "decision_interval": 1})
    assert tag != learner_tag("tuned", {"decision_interval": 2, "n_step": 24})
    assert run_dir_of(tmp_path, budget, "ours-p1", 3, tag) == tmp_path / f"tiny-{tag}" / "runs/ours-p1/p0.01/seed3"
    assert run_dir_of(tmp_path, budget, "ours-p1", 3, prob=0) == tmp_path / "tiny" / "runs/ours-p1/p0/seed3"


def test_an_agent_hp_reaches_that_agent_only_and_shared_hps_keep_their_folder():
    from advdrive.experiment.reproduce import reproduce_hp, reproduce_specs
    from advdrive.experiment.tables import learner_tag

    hp = reproduce_hp(["decision_interval=1", "ours-p1:option_prior=1", "ours-p3:option_prior=2",
                       "ours-p3:lr_decay_steps=1000"])
    assert hp == {"decision_interval": 1, "ours-p1": {"option_prior": 1.0},
                  "ours-p3": {"option_prior": 2.0, "lr_decay_steps": 1000}}
    specs = reproduce_specs(Budget("tiny", 100, 20), [0, 1], SHORT, "tuned", hp)
    cfg = {(s.method, s.seed): s.dqn_config() for s in specs if s.learns}
    assert [cfg[m, 0].option_prior for m in ("primitive", "ours-p1", "ours-p3")] == [0.0, 1.0, 2.0]
    assert [cfg[m, 1].lr_decay_steps for m in ("primitive", "ours-p1", "ours-p3")] == [0, 0, 1000]
    assert {c.decision_interval for c in cfg.values()} == {1}
    # without agent entries the specs and the folder are as before: the 16 ms headline's runs resume
    shared = ["decision_interval=1", "n_step=24", "gamma=0.99874", "train_frequency=32", "target_update_steps=800",
              "advantage_alpha=0.9", "epsilon_start=0.0125", "epsilon_end=0.0025"]
    assert learner_tag("tuned", reproduce_hp(shared)) == "tuned+hp766d1292"
    assert learner_tag("tuned", hp) != learner_tag("tuned", {"decision_interval": 1})
    with pytest.raises(ValueError, match="'ours-p2' is not an agent.*primitive, ours-p1, ours-p3"):
        reproduce_hp(["ours-p2:option_prior=1"])
    with pytest.raises(ValueError, match="option_prior.*'primitive' has no planner"):
        reproduce_specs(Budget("tiny", 100, 20), [0], SHORT, "tuned", reproduce_hp(["primitive:option_prior=1"]))


def test_a_bad_hp_is_refused_naming_the_field_before_any_work(tmp_path, capsys):
    from advdrive.cli.main import main

    code = main(["reproduce", "--hp", "decision_intervall=1", "--out", str(tmp_path / "out"),
                 "--runs", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert code != 0 and "decision_intervall" in err and "decision_interval" in err
    assert not (tmp_path / "runs").exists()


def _another_output(tiny_out, tmp_path, name, **change):
    """A copy of the tiny reproduce output with its probability or decision interval changed."""
    import shutil

    folder = tmp_path / name
    folder.mkdir()
    for f in ("table1.json", "figure2.csv", "evaluations.json"):
        shutil.copy(tiny_out / f, folder / f)
    table = json.loads((folder / "table1.json").read_text())
    if "prob" in change:
        table["scenario"]["adversary_lane_change_prob"] = change["prob"]
    if "interval" in change:
        for settings in table["learners"].values():
            settings["decision_interval"] = change["interval"]
    (folder / "table1.json").write_text(json.dumps(table))
    return folder


def test_robustness_across_outputs_has_a_point_per_method_and_probability(tiny, tmp_path, capsys):
    from advdrive.cli.main import main

    out, table = tiny
    other = _another_output(out, tmp_path, "p0", prob=0.0)
    assert main(["figures", "robustness", str(out), str(other), "--out", str(tmp_path / "rob.png")]) == 0
    assert matplotlib.image.imread(tmp_path / "rob.png").shape[2] in (3, 4)
    rows = list(csv.DictReader(open(tmp_path / "rob.csv")))
    assert len(rows) == 6 * 2 * 2  # methods x probabilities x (collision, success)
    assert sorted({r["adversary_prob"] for r in rows}) == ["0.0", str(SHORT.adversary_lane_change_prob)]
    collision = next(r for r in rows if r["method"] == "p3" and r["metric"] == "collision" and r["results"] == str(out))
    assert float(collision["mean"]) == pytest.approx(table["methods"]["p3"]["over_seeds"]["collision"]["mean"])
    code = main(["figures", "robustness", str(out), str(out), "--out", str(tmp_path / "twice.png")])
    assert code != 0 and "one folder per probability" in capsys.readouterr().err


def test_robustness_of_two_intervals_draws_each_agent_per_interval_and_each_planner_once(tiny, tmp_path):
    from advdrive.experiment.across import write_robustness

    out, table = tiny
    coarse = _another_output(out, tmp_path, "i8", interval=8)
    rows = write_robustness([out, coarse], tmp_path / "both.png")
    learners = sorted(table["learners"])
    assert sorted((r["method"], r["decision_interval"]) for r in rows if r["method"] in learners) == sorted(
        (m, i) for m in learners for i in (1, 8))
    planners = [r for r in rows if r["method"] not in learners]
    assert sorted(r["method"] for r in planners) == ["p1", "p2", "p3"]
    assert all(r["decision_interval"] is None and r["results"] == str(out) for r in planners)
    csv_rows = list(csv.DictReader(open(tmp_path / "both.csv")))
    assert {r["decision_interval"] for r in csv_rows if r["method"] == "p3"} == {""}
    assert {r["decision_interval"] for r in csv_rows if r["method"] == "primitive"} == {"1", "8"}
    assert matplotlib.image.imread(tmp_path / "both.png").shape[2] in (3, 4)
    with pytest.raises(ValueError, match="decision interval 8: give one folder per probability"):
        write_robustness([coarse, _another_output(out, tmp_path, "i8-again", interval=8)], tmp_path / "x.png")


def test_figure2_per_interval_draws_a_column_per_output_and_refuses_mixed_intervals(tiny, tmp_path, capsys):
    from advdrive.cli.main import main
    from advdrive.experiment.across import write_figure2_by_interval

    out, _ = tiny
    coarse = _another_output(out, tmp_path, "i8", interval=8)
    assert write_figure2_by_interval([coarse, out], tmp_path / "iv.png") == [1, 8]
    image = matplotlib.image.imread(tmp_path / "iv.png")
    assert image.shape[1] > image.shape[0]  # two columns side by side
    table = json.loads((coarse / "table1.json").read_text())
    table["learners"]["primitive"]["decision_interval"] = 2
    (coarse / "table1.json").write_text(json.dumps(table))
    code = main(["figures", "intervals", str(out), str(coarse), "--out", str(tmp_path / "mixed.png")])
    assert code != 0 and "decision intervals [2, 8]" in capsys.readouterr().err


def _evaluation(outcomes: list[str], seeds: list[int]) -> dict:
    return {"per_episode": {"seed": seeds, "outcome": outcomes, "mean_speed_kmh": [50.0 + (o == "success")
                                                                                 for o in outcomes]}}


def test_an_agent_s_table_1_interval_counts_its_training_seeds_and_its_episodes():
    """Three seeds collide in 10%, 20% and 30% of the same 200 episodes: pooled as 600 independent episodes the
    interval leaves out that spread; Table 1's is the two-way bootstrap's, whatever order each run drove them in.
    One run, or runs on other episodes, keep the interval over episodes."""
    import numpy as np

    from advdrive.evaluate import crossed
    from advdrive.evaluate.stats import Rate
    from advdrive.experiment.tables import over_seeds_and_episodes

    episodes = list(range(1000, 1200))
    matrix = np.array([[i % 10 < k for i in range(200)] for k in (1, 2, 3)])
    runs = [_evaluation(["collision" if c else "success" for c in row], episodes) for row in matrix]
    runs[2] = {"per_episode": {k: v[::-1] for k, v in runs[2]["per_episode"].items()}}  # another order, same episodes
    found = over_seeds_and_episodes(runs)
    expected = crossed.rate(matrix)
    assert (found["collision"]["low"], found["collision"]["high"]) == (expected["low"], expected["high"])
    assert found["collision"]["mean"] == pytest.approx(20.0)
    narrow = Rate.of(120, 600)  # what pooling the 600 episodes gives
    assert found["collision"]["high"] - found["collision"]["low"] > 2 * 100 * (narrow.high - narrow.low)
    assert found["timeout"]["low"] == 0.0 and 0.0 < found["timeout"]["high"] < 1.0  # none in 600: the exact bound
    assert 40.0 < found["speed"]["low"] < found["speed"]["mean"] < found["speed"]["high"] < 60.0  # not clipped to 1
    assert over_seeds_and_episodes(runs[:1]) is None
    assert over_seeds_and_episodes([runs[0], _evaluation(["success"] * 200, list(range(200)))]) is None


@pytest.mark.parametrize("folder", ["results/headline/interval8-p0.01", "results/headline/interval1-trust-p0"])
def test_the_committed_table_1_is_what_this_code_writes_from_its_evaluations(folder, tmp_path):
    """``scripts/table1_again.py`` on a copy of a committed reproduce folder writes its table1.md, .csv and .json
    byte for byte: the committed tables are this code's, from the committed episodes."""
    import runpy
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    copy = tmp_path / "folder"
    shutil.copytree(root / folder, copy)
    script = runpy.run_path(str(root / "scripts" / "table1_again.py"))
    assert script["main"]([str(copy)]) == 0
    for name in ("table1.md", "table1.csv", "table1.json"):
        assert (copy / name).read_bytes() == (root / folder / name).read_bytes(), name
