"""`advdrive claims` on hand-built reproduce folders with known answers: the verdicts, the named tests,
paired tests only where the episodes are shared."""

import csv
import json

import numpy as np
import pytest

from advdrive.experiment.claims import against, claims


def _evaluation(outcomes: list[str], seeds: list[int] | None) -> dict:
    per_episode = {"outcome": outcomes}
    if seeds is not None:
        per_episode["seed"] = seeds
    return {"per_episode": per_episode}


def _folder(tmp_path, collisions: dict[str, list[int]], paired: bool = True, episodes: int = 200):
    """Per method a collision count per seed; the rest of the episodes are successes."""
    rng = np.random.default_rng(0)
    seeds = list(range(10_000, 10_000 + episodes)) if paired else None
    evaluations = {}
    for method, counts in collisions.items():
        runs = []
        for count in counts:
            outcome = np.array(["success"] * episodes, dtype=object)
            outcome[rng.choice(episodes, count, replace=False)] = "collision"
            runs.append(_evaluation(list(outcome), seeds))
        evaluations[method] = runs
    (tmp_path / "evaluations.json").write_text(json.dumps(evaluations))
    (tmp_path / "table1.json").write_text(json.dumps({"seeds": 5, "preset": {"name": "tuned"}}))
    with open(tmp_path / "figure2.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent", "seed", "block", "episodes", "collision_rate", "mean_reward", "planner_fraction"])
        for agent, level in (("ours-p1", 0.1), ("primitive", 0.3)):
            for seed in range(5):
                for block in range(1, 41):
                    w.writerow([agent, seed, block, 50 * block, level + 0.01 * seed, 0, 0])
    return tmp_path


def test_a_clear_difference_is_reproduced_and_a_reversed_one_says_so(tmp_path):
    found = claims(_folder(tmp_path, {"ours-p1": [4, 6, 5, 7, 3], "primitive": [30, 34, 28, 31, 33],
                                      "p3": [2]}))
    rows = {(c["claim"], c["comparison"], c["metric"]): c for c in found["claims"]}
    early = rows[(1, "ours-p1 vs primitive", "training collision % over the first 1,000 episodes")]
    assert early["verdict"] == "reproduced" and early["difference"] == pytest.approx(-20.0)
    assert "Welch" in early["test"]
    versus_primitive = rows[(2, "ours-p1 vs primitive", "test collision %")]
    assert versus_primitive["verdict"] == "reproduced" and versus_primitive["p"] < 0.001
    assert "Welch" in versus_primitive["test"] and versus_primitive["mcnemar"]["pairs"] == 5 * 200
    assert versus_primitive["probability_of_improvement"]["value"] == pytest.approx(1.0)
    versus_p3 = rows[(2, "ours-p1 vs p3", "test collision %")]  # p3 collides less: the claim is reversed
    assert versus_p3["verdict"] == "reversed" and "paired" in versus_p3["test"]
    assert versus_p3["mcnemar"]["pairs"] == 5 * 200
    assert (tmp_path / "claims.md").read_text().count("| 2 |") == 4  # collision and success, two others
    assert json.loads((tmp_path / "claims.json").read_text())["claims"][0]["claim"] == 1


def test_a_difference_within_the_noise_is_not_shown(tmp_path):
    found = claims(_folder(tmp_path, {"ours-p1": [20, 26, 22, 30, 18], "primitive": [24, 21, 27, 19, 25]}))
    row = next(c for c in found["claims"] if c["metric"] == "test collision %")
    assert row["verdict"] == "not shown" and row["p"] > 0.3


def test_seeds_that_all_match_the_planner_have_no_test_and_the_table_says_so(tmp_path):
    """Every seed and the planner without a collision (p = 0 at its best): no spread, so no t-test, and the
    tables print "—" where a p-value would be, not nan."""
    found = claims(_folder(tmp_path, {"ours-p3": [0, 0, 0, 0, 0], "p3": [0]}))
    row = next(c for c in found["claims"] if c["comparison"] == "ours-p3 vs p3" and c["metric"] == "test collision %")
    assert row["verdict"] == "not shown" and np.isnan(row["p"]) and row["mcnemar"]["p"] == 1.0
    text = (tmp_path / "claims.md").read_text()
    assert "nan" not in text and "| paired over the shared episodes, t-test over training seeds (two-sided); " \
        "McNemar p = 1 | — | **not shown** |" in text and "p = —" in text


def test_episodes_that_were_not_shared_get_no_paired_test(tmp_path):
    """Results made before paired episodes (no per-episode seeds): a planner is compared as a fixed rate."""
    found = claims(_folder(tmp_path, {"ours-p1": [4, 6, 5, 7, 3], "p3": [40]}, paired=False))
    row = next(c for c in found["claims"] if c["comparison"] == "ours-p1 vs p3" and c["metric"] == "test collision %")
    assert "mcnemar" not in row and "not shared" in row["test"]
    assert row["difference"] == pytest.approx(2.5 - 20.0) and row["verdict"] == "reproduced"


def test_agents_that_met_different_episodes_are_compared_over_seeds(tmp_path):
    found = claims(_folder(tmp_path, {"ours-p1": [4, 6, 5, 7, 3], "primitive": [30, 34, 28, 31, 33]}, paired=False))
    row = next(c for c in found["claims"]
               if c["comparison"] == "ours-p1 vs primitive" and c["metric"] == "test collision %")
    assert "mcnemar" not in row and "Welch" in row["test"] and row["verdict"] == "reproduced"


def test_claim_1_as_sample_efficiency_reads_the_snapshots_greedy_scores(tmp_path):
    folder = _folder(tmp_path, {"ours-p1": [4, 6, 5, 7, 3], "primitive": [30, 34, 28, 31, 33]})
    with open(folder / "sample_efficiency.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent", "seed_index", "episodes", "score"])
        for agent, level in (("ours-p1", 40.0), ("primitive", 60.0)):  # ours-p1's snapshots score lower
            for seed in range(5):
                w.writerows([agent, seed, 500 * k, level + seed + k] for k in range(1, 21))
    rows = [c for c in claims(folder)["claims"] if c["metric"].startswith("greedy")]
    assert [r["metric"] for r in rows] == ["greedy success - collision % over all of training",
                                           "greedy success - collision % over the first 1,000 episodes"]
    assert all(r["verdict"] == "reversed" and r["difference"] == pytest.approx(-20.0) for r in rows)


def test_every_learned_agent_is_set_against_the_best_planner_on_both_metrics(tmp_path):
    """P3 (30 of 200 collisions) beats P1 (60), so it is the planner to beat; primitive is ahead of it on both
    metrics, ours-p1 (the same collisions as P3) is not."""
    found = claims(_folder(tmp_path, {"ours-p1": [30, 34, 28, 31, 33], "primitive": [4, 6, 5, 7, 3],
                                      "p1": [60], "p3": [30]}))
    ahead = {a["agent"]: a for a in found["ahead_of_best_planner"]}
    assert {a["planner"] for a in ahead.values()} == {"p3"}
    assert ahead["primitive"]["ahead"] and [r["verdict"] for r in ahead["primitive"]["rows"]] == ["reproduced"] * 2
    assert not ahead["ours-p1"]["ahead"]
    assert ahead["primitive"]["rows"][0]["difference"] == pytest.approx(2.5 - 15.0)
    assert "| primitive |" in (tmp_path / "claims.md").read_text().split("best planner (P3")[1]


def test_against_sets_each_agent_against_the_same_agent_of_another_output(tmp_path):
    for name in ("interval1", "interval8", "old"):
        (tmp_path / name).mkdir()
    fine = _folder(tmp_path / "interval1", {"ours-p1": [5, 6, 4, 5, 6], "primitive": [30, 32, 28, 31, 29]})
    coarse = _folder(tmp_path / "interval8", {"ours-p1": [6, 5, 5, 4, 6], "primitive": [10, 12, 9, 11, 10]})
    found = against(fine, coarse)
    rows = {(r["agent"], r["metric"]): r for r in found["rows"]}
    assert sorted(rows) == [("ours-p1", "test collision %"), ("ours-p1", "test success %"),
                            ("primitive", "test collision %"), ("primitive", "test success %")]
    worse = rows[("primitive", "test collision %")]  # 30 against 10.4 of 200 a seed: 9.8 points more, plainly
    assert worse["difference"] == pytest.approx(9.8) and worse["p"] < 1e-5 and worse["mcnemar"]["pairs"] == 1000
    assert rows[("ours-p1", "test collision %")]["p"] > 0.5
    table = (fine / "against-interval8.md").read_text()
    assert "| primitive | test collision % |" in table and "**higher**" in table and "**not shown**" in table
    change = next(r for r in found["changes"] if r["metric"] == "test collision %")  # primitive +9.8, ours-p1 0
    assert change["agent"] == "ours-p1" and change["agent_change"] == pytest.approx(0.0)
    assert change["difference"] == pytest.approx(9.8) and change["p"] < 1e-4
    assert "## Each agent's change against primitive's" in table
    unpaired = _folder(tmp_path / "old", {"ours-p1": [5, 6, 4, 5, 6]}, paired=False)
    with pytest.raises(ValueError, match="not the same ones"):
        against(fine, unpaired)


# ---- the committed summaries are gzipped (issue 35): every reader takes evaluations.json.gz
def test_a_gzipped_evaluations_file_reads_as_the_plain_one_and_keeps_its_digest(tmp_path):
    import gzip

    from advdrive.core.files import read_bytes_or_gz
    from advdrive.experiment.reproduce import input_digests

    plain, packed = tmp_path / "plain", tmp_path / "packed"
    plain.mkdir(), packed.mkdir()
    text = json.dumps({"p3": [{"per_episode": {"outcome": ["success", "collision"]}}]}).encode()
    (plain / "evaluations.json").write_bytes(text)
    (packed / "evaluations.json.gz").write_bytes(gzip.compress(text, mtime=0))
    assert read_bytes_or_gz(packed / "evaluations.json") == text
    # table1.json names the file by the digest of what was written, so a gzipped copy still checks out
    assert input_digests(packed)["evaluations.json"] == input_digests(plain)["evaluations.json"] is not None
    (packed / "evaluations.json").write_bytes(b"{}")  # the plain file, where there, is the one read
    assert read_bytes_or_gz(packed / "evaluations.json") == b"{}"
    with pytest.raises(FileNotFoundError):
        read_bytes_or_gz(tmp_path / "neither.json")
    (tmp_path / "cut.json.gz").write_bytes(gzip.compress(text)[:20])
    with pytest.raises(OSError, match="cut.json.gz is not a whole gzip file"):
        read_bytes_or_gz(tmp_path / "cut.json")


def test_the_committed_full_protocol_folder_regenerates_its_claims_from_the_gzipped_evaluations(tmp_path, monkeypatch):
    import shutil
    from pathlib import Path

    committed = Path(__file__).resolve().parent.parent / "results" / "full"
    assert (committed / "evaluations.json.gz").is_file() and not (committed / "evaluations.json").exists()
    folder = tmp_path / "results" / "full"
    shutil.copytree(committed, folder)
    monkeypatch.chdir(tmp_path)  # claims.md names the folder as given: results/full, as committed
    for name in ("claims.md", "claims.json"):
        (folder / name).unlink()
    claims(Path("results/full"))
    for name in ("claims.md", "claims.json"):
        assert (folder / name).read_bytes() == (committed / name).read_bytes(), name
