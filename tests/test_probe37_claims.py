"""Issue 37's probe of the reading side: ``advdrive claims`` and ``advdrive figures robustness / intervals`` on
hand-built reproduce folders (and the committed ``results/``), and the wording of a few messages."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from advdrive.cli.main import main
from advdrive.experiment.across import robustness_rows
from advdrive.experiment.claims import against, claims

REPO = Path(__file__).resolve().parents[1]
CURVE_HEADER = ["agent", "seed", "block", "episodes", "collision_rate", "mean_reward", "planner_fraction"]


def _evaluations(collisions: dict[str, list[int]], episodes: int) -> dict:
    """Per method one evaluation per collision count, over the same episodes (env seeds 10,000 + i)."""
    rng = np.random.default_rng(0)
    out = {}
    for method, counts in collisions.items():
        runs = []
        for count in counts:
            outcome = np.array(["success"] * episodes, dtype=object)
            outcome[rng.choice(episodes, count, replace=False)] = "collision"
            runs.append({"per_episode": {"outcome": list(outcome), "seed": list(range(10_000, 10_000 + episodes))}})
        out[method] = runs
    return out


def _over_seeds(values: list[float]) -> dict:
    mean = float(np.mean(values))
    low, high = (None, None) if len(values) == 1 else (max(0.0, mean - 1), min(100.0, mean + 1))
    return {"n": len(values), "mean": mean, "mean_low": low, "mean_high": high, "per_seed": values}


def _folder(path: Path, collisions: dict[str, list[int]], *, episodes: int = 200, prob: float | None = 0.01,
            learners: bool = True, interval: int = 1) -> Path:
    """A reproduce output: evaluations.json, table1.json (its scenario and learners unless told otherwise) and
    figure2.csv, with per method a collision count per seed."""
    path.mkdir(parents=True, exist_ok=True)
    evaluations = _evaluations(collisions, episodes)
    (path / "evaluations.json").write_text(json.dumps(evaluations))
    methods = {m: {"seeds": len(c), "over_seeds": {"collision": _over_seeds([100 * k / episodes for k in c]),
                                                   "success": _over_seeds([100 - 100 * k / episodes for k in c])}}
               for m, c in collisions.items()}
    table = {"seeds": max(len(c) for c in collisions.values()), "preset": {"name": "tuned"}, "methods": methods}
    if prob is not None:
        table["scenario"] = {"adversary_lane_change_prob": prob}
    if learners:
        table["learners"] = {m: {"decision_interval": interval} for m in collisions if m not in ("p1", "p2", "p3")}
    (path / "table1.json").write_text(json.dumps(table))
    with open(path / "figure2.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CURVE_HEADER)
        for agent in (m for m in collisions if m not in ("p1", "p2", "p3")):
            for seed in range(len(collisions[agent])):
                for block in range(1, 21):
                    w.writerow([agent, seed, block, 50 * block, 0.2 if agent == "primitive" else 0.1, 0, 0])
    return path


def _run(argv, capsys):
    capsys.readouterr()
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _one_line(err: str, *names: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("advdrive: error: "), err
    assert all(n in lines[0] for n in names), (names, err)
    return lines[0]


# ---- #4: no spread over seeds, a clear difference -----------------------------------------------------------
def test_seeds_without_spread_against_a_planner_get_the_two_way_bootstrap_and_can_be_shown(tmp_path):
    """Five seeds at 0 collisions each against P3's 12 on the same 1,000 episodes: the paired t-test has no
    spread to work with (p = NaN), the two-way bootstrap over seeds and episodes has (the planner's rate varies
    with the episodes), so the strongest result is not called "not shown"."""
    found = claims(_folder(tmp_path, {"ours-p3": [0] * 5, "p3": [12]}, episodes=1000))
    row = next(c for c in found["claims"] if c["comparison"] == "ours-p3 vs p3" and c["metric"] == "test collision %")
    assert "bootstrap" in row["test"] and np.isfinite(row["p"]) and row["p"] < 0.05
    assert row["difference"] == pytest.approx(-1.2) and row["verdict"] == "reproduced"
    assert row["interval"][0] < -1.2 < row["interval"][1] < 0 and row["mcnemar"]["pairs"] == 5 * 1000
    assert "**reproduced**" in (tmp_path / "claims.md").read_text()


def test_learners_without_spread_and_a_nonzero_difference_get_the_two_way_bootstrap(tmp_path):
    found = claims(_folder(tmp_path, {"ours-p1": [0] * 5, "primitive": [20] * 5}, episodes=500))
    row = next(c for c in found["claims"]
               if c["comparison"] == "ours-p1 vs primitive" and c["metric"] == "test collision %")
    assert "bootstrap" in row["test"] and row["p"] < 0.05 and row["verdict"] == "reproduced"


def test_seeds_without_spread_and_no_difference_still_have_no_test(tmp_path):
    found = claims(_folder(tmp_path, {"ours-p3": [0] * 5, "p3": [0]}))
    row = next(c for c in found["claims"] if c["comparison"] == "ours-p3 vs p3" and c["metric"] == "test collision %")
    assert np.isnan(row["p"]) and row["verdict"] == "not shown" and "bootstrap" not in row["test"]


# ---- #6: a table without `learners` ---------------------------------------------------------------------------
def test_robustness_counts_the_agents_of_a_table_without_learners_once_whatever_the_order(tmp_path):
    old = _folder(tmp_path / "old", {"ours-p1": [4, 6], "p1": [30]}, learners=False)
    new = _folder(tmp_path / "new", {"ours-p1": [5, 5], "p1": [30]}, interval=8)
    for order in ([old, new], [new, old]):
        rows = robustness_rows(order)
        agents = sorted((r["results"], r["decision_interval"]) for r in rows if r["method"] == "ours-p1")
        assert agents == sorted([(str(old), None), (str(new), 8)]), order
        assert [r["method"] for r in rows].count("p1") == 1, order


# ---- #9 and #20: garbled, older or out-of-range files ------------------------------------------------------
def test_figures_robustness_on_the_committed_results_folder_is_one_line_naming_the_file(tmp_path, capsys):
    code, err = _run(["figures", "robustness", REPO / "results", "--out", tmp_path / "r.png"], capsys)
    assert code == 2
    _one_line(err, "table1.json", "scenario")


TABLE_DAMAGE = {
    "a list": [1, 2],
    "preset a string": {"seeds": 5, "preset": "tuned", "methods": {}},
    "code a list": {"seeds": 5, "code": [1], "methods": {}},
    "seeds text": {"seeds": "five", "methods": {}},
}
EVALUATIONS_DAMAGE = {
    "a list": [1],
    "an empty object": {},
    "no per_episode": {"p3": [{"rates": {}}]},
    "an evaluation a number": {"p3": [3]},
    "no outcomes": {"p3": [{"per_episode": {"outcome": []}}]},
    "an unknown outcome": {"p3": [{"per_episode": {"outcome": ["collision", "crash"]}}]},
    "an outcome a number": {"p3": [{"per_episode": {"outcome": ["collision", 5]}}]},
    "seeds too few": {"p3": [{"per_episode": {"outcome": ["collision", "success"], "seed": [1]}}]},
    "a seed negative": {"p3": [{"per_episode": {"outcome": ["collision"], "seed": [-1]}}]},
}
SAMPLE_EFFICIENCY_DAMAGE = {
    "text in a number": "agent,seed_index,episodes,score\nours-p1,0,500,high\n",
    "a renamed header": "agent,seed,episodes,score\nours-p1,0,500,1\n",
    "a field too few": "agent,seed_index,episodes,score\nours-p1,0,500\n",
    "nan": "agent,seed_index,episodes,score\nours-p1,0,500,nan\n",
    "out of range": "agent,seed_index,episodes,score\nours-p1,0,500,250\n",
    "negative episodes": "agent,seed_index,episodes,score\nours-p1,0,-500,10\n",
}


@pytest.mark.parametrize("damage", sorted(TABLE_DAMAGE))
def test_claims_on_a_garbled_table1_is_one_line_naming_the_file(tmp_path, capsys, damage):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "p3": [12]})
    (folder / "table1.json").write_text(json.dumps(TABLE_DAMAGE[damage]))
    code, err = _run(["claims", folder], capsys)
    assert code == 2
    _one_line(err, str(folder / "table1.json"))


@pytest.mark.parametrize("damage", sorted(EVALUATIONS_DAMAGE))
def test_claims_on_a_garbled_evaluations_file_is_one_line_naming_the_file(tmp_path, capsys, damage):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "p3": [12]})
    (folder / "evaluations.json").write_text(json.dumps(EVALUATIONS_DAMAGE[damage]))
    code, err = _run(["claims", folder], capsys)
    assert code == 2
    _one_line(err, str(folder / "evaluations.json"))
    other = _folder(tmp_path / "other", {"ours-p1": [4, 6]})
    code, err = _run(["claims", other, "--against", folder], capsys)
    assert code == 2
    _one_line(err, str(folder / "evaluations.json"))


@pytest.mark.parametrize("damage", sorted(SAMPLE_EFFICIENCY_DAMAGE))
def test_claims_on_a_garbled_sample_efficiency_file_is_one_line_naming_the_file_and_line(tmp_path, capsys, damage):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "primitive": [20, 22]})
    (folder / "sample_efficiency.csv").write_text(SAMPLE_EFFICIENCY_DAMAGE[damage])
    code, err = _run(["claims", folder], capsys)
    assert code == 2
    _one_line(err, str(folder / "sample_efficiency.csv"), "line 2")


@pytest.mark.parametrize("value", ["nan", "-0.1", "1.5", "inf"])
def test_a_training_rate_that_is_not_a_proportion_is_refused_naming_the_file_and_line(tmp_path, capsys, value):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "primitive": [20, 22]})
    rows = (folder / "figure2.csv").read_text().splitlines()
    first = rows[1].split(",")
    first[4] = value
    (folder / "figure2.csv").write_text("\n".join([rows[0], ",".join(first), *rows[2:]]) + "\n")
    code, err = _run(["claims", folder], capsys)
    assert code == 2
    _one_line(err, str(folder / "figure2.csv"), "line 2", "collision_rate")
    code, err = _run(["figures", "intervals", folder, "--out", tmp_path / "i.png"], capsys)
    assert code == 2
    _one_line(err, str(folder / "figure2.csv"), "line 2")


TABLE_FIGURE_DAMAGE = {
    "no scenario": lambda t: t.pop("scenario"),
    "a probability above 1": lambda t: t["scenario"].update(adversary_lane_change_prob=1.5),
    "a probability text": lambda t: t["scenario"].update(adversary_lane_change_prob="x"),
    "no methods": lambda t: t.pop("methods"),
    "a mean nan": lambda t: t["methods"]["p1"]["over_seeds"]["collision"].update(mean=float("nan")),
    "a mean negative": lambda t: t["methods"]["p1"]["over_seeds"]["collision"].update(mean=-3.0),
    "a mean above 100": lambda t: t["methods"]["ours-p1"]["over_seeds"]["success"].update(mean=150.0),
    "a low text": lambda t: t["methods"]["ours-p1"]["over_seeds"]["success"].update(mean_low="x"),
    "no n": lambda t: t["methods"]["ours-p1"]["over_seeds"]["success"].pop("n"),
    "over_seeds a list": lambda t: t["methods"]["ours-p1"].update(over_seeds=[1]),
    "an interval text": lambda t: t["learners"]["ours-p1"].update(decision_interval="8"),
    "no interval": lambda t: t["learners"]["ours-p1"].pop("decision_interval"),
}


@pytest.mark.parametrize("damage", sorted(TABLE_FIGURE_DAMAGE))
def test_figures_on_a_garbled_or_out_of_range_table1_is_one_line_naming_the_file(tmp_path, capsys, damage):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "p1": [30]})
    table = json.loads((folder / "table1.json").read_text())
    TABLE_FIGURE_DAMAGE[damage](table)
    (folder / "table1.json").write_text(json.dumps(table))
    code, err = _run(["figures", "robustness", folder, "--out", tmp_path / "r.png"], capsys)
    assert code == 2
    _one_line(err, str(folder / "table1.json"))


# ---- #22, #23, #24 -------------------------------------------------------------------------------------------
def test_figures_refuse_a_folder_given_twice(tmp_path, capsys):
    folder = _folder(tmp_path / "out", {"ours-p1": [4, 6], "primitive": [20, 22]})
    for kind in ("intervals", "robustness"):
        code, err = _run(["figures", kind, folder, tmp_path / "out" / ".." / "out", "--out", tmp_path / "f.png"],
                         capsys)
        assert code == 2, kind
        _one_line(err, str(folder), "twice")
    assert not (tmp_path / "f.png").exists()


def test_against_refuses_another_folder_of_the_same_name_naming_both(tmp_path, capsys):
    mine = _folder(tmp_path / "mine", {"ours-p1": [4, 6], "primitive": [20, 22]})
    first = _folder(tmp_path / "a" / "p0", {"ours-p1": [5, 5], "primitive": [21, 20]})
    second = _folder(tmp_path / "b" / "p0", {"ours-p1": [8, 9], "primitive": [30, 31]})
    against(mine, first)
    written = (mine / "against-p0.md").read_text()
    code, err = _run(["claims", mine, "--against", second], capsys)
    assert code == 2
    _one_line(err, str(first), str(second))
    assert (mine / "against-p0.md").read_text() == written
    against(mine, first)  # the same folder again: rewritten, as before


def test_an_interval_that_does_not_exist_is_a_dash_not_nan(tmp_path):
    """One seed a side: no interval over seeds; the tables print [—], not [+nan, +nan]."""
    mine = _folder(tmp_path / "one", {"ours-p1": [4], "primitive": [20], "p3": [12]})
    other = _folder(tmp_path / "other", {"ours-p1": [5], "primitive": [25]})
    claims(mine)
    against(mine, other)
    for name in ("claims.md", "against-other.md"):
        text = (mine / name).read_text()
        assert "nan" not in text and "[—]" in text, name


# ---- #25, #26, #21: the wording of --hp's fixed fields, -0, sweep's last line, init_from up front ------------
def test_hp_seed_names_seeds_and_reads_right(tmp_path, capsys):
    from advdrive.experiment.jobs import make_specs

    with pytest.raises(ValueError, match="seed: set by each job, not by --hp") as refused:
        make_specs(["primitive"], [0], [0.01], train_episodes=10, test_episodes=5, dqn={"seed": 3})
    assert "--seeds" in str(refused.value) and "come" not in str(refused.value)
    code, err = _run(["reproduce", "--hp", "seed=3", "--out", tmp_path / "results", "--runs", tmp_path / "runs",
                      "--human", tmp_path / "none.jsonl"], capsys)
    assert code == 2
    line = _one_line(err, "--seeds")
    assert "come" not in line and "--methods" not in line
    assert not (tmp_path / "results").exists()


def test_minus_zero_gets_the_job_id_of_zero_and_sweep_says_only_what_it_wrote(tmp_path, capsys):
    from advdrive.experiment.jobs import make_specs

    assert make_specs(["p1"], [0], [-0.0], train_episodes=1, test_episodes=1)[0].id == "p1/p0/seed0"
    capsys.readouterr()
    code = main(["sweep", "--methods", "p1", "--seeds", "1", "--adversary-prob=-0", "--episodes", "1",
                 "--test-episodes", "1", "--no-progress", "--workers", "1", "--out", str(tmp_path / "sweep"),
                 "--set", "max_steps=40"])
    out = capsys.readouterr().out
    results = tmp_path / "sweep" / "results" / "p1"
    assert code == 0 and (results / "p0" / "seed0.json").is_file() and not (results / "p-0").exists()
    last = out.strip().splitlines()[-1]
    assert "learning_curves.png" not in last and "no learning curves" in last, last
    assert not (tmp_path / "sweep" / "learning_curves.png").exists()


def test_a_bad_init_from_of_one_seed_is_refused_when_the_jobs_are_made(tmp_path):
    from advdrive.experiment.jobs import make_specs

    (tmp_path / "runs" / "primitive" / "seed0").mkdir(parents=True)
    init = str(tmp_path / "runs" / "{agent}" / "seed{seed}")
    assert len(make_specs(["primitive"], [0], [0.01], train_episodes=10, test_episodes=5,
                          dqn={"init_from": init})) == 1
    with pytest.raises(ValueError, match=r"init_from=.*seed1 \(primitive seed 1\)"):
        make_specs(["primitive"], [0, 1], [0.01], train_episodes=10, test_episodes=5, dqn={"init_from": init})
    with pytest.raises(ValueError, match="no pretrained model"):
        make_specs(["primitive"], [0], [0.01], train_episodes=10, test_episodes=5,
                   dqn={"init_from": "pretrained:bogus/seed{seed}"})


# ---- #17: claims on a results folder that cannot be written ---------------------------------------------------
def _unwritable(monkeypatch, folder: Path) -> None:
    """``folder`` refuses new files, as a read-only mount does (chmod is no bar to root, who runs CI here)."""
    import tempfile

    made = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve() == folder.resolve():
            raise PermissionError(13, "Permission denied")
        return made(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)


def test_claims_on_a_folder_that_cannot_be_written_names_it_and_writes_elsewhere_with_out(tmp_path, capsys,
                                                                                           monkeypatch):
    results = _folder(tmp_path / "shared", {"ours-p1": [4, 6, 5], "primitive": [9, 11, 10], "p3": [12]})
    before = sorted(p.name for p in results.iterdir())
    _unwritable(monkeypatch, results)
    code, err = _run(["claims", results], capsys)
    assert code == 2
    _one_line(err, "RESULTS_DIR", str(results), "cannot write", "--out DIR")
    out = tmp_path / "mine"
    assert main(["claims", str(results), "--out", str(out)]) == 0
    assert {"claims.md", "claims.json"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "claims.json").read_text())["results"] == str(results)
    other = _folder(tmp_path / "other" / "interval8", {"ours-p1": [5, 7, 6], "primitive": [9, 12, 10], "p3": [12]})
    assert main(["claims", str(results), "--against", str(other), "--out", str(out)]) == 0
    assert (out / "against-interval8.md").is_file()
    assert sorted(p.name for p in results.iterdir()) == before  # nothing was written in the shared folder
