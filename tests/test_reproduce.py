"""A tiny ``reproduce`` run writes Table 1 (md, csv, json), Figure 2 and its curve data."""

import csv
import json

import matplotlib.image
import pytest

from advdrive.config import ScenarioConfig
from advdrive.experiment import Budget
from advdrive.policies import METHOD_ORDER
from advdrive.sweep.reproduce import reproduce

SHORT = ScenarioConfig(max_steps=400)  # an untrained agent may dawdle: cap its episodes


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    table = reproduce(budget=Budget("tiny", 100, 20), out_dir=out, runs_dir=out / "runs", workers=1, scenario=SHORT,
                      progress=False)
    return out, table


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
