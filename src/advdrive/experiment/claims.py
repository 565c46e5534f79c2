"""The paper's claims, tested on a ``reproduce`` output folder (``advdrive claims RUN_DIR``): each
claim, the comparison, the named test, its p-value, the difference with its interval, and a verdict.

- **Claim 1** (sec. 4.2, Figure 2): "our approach learns much faster". As the paper measures it, the
  training collision rate per block of 50 episodes: per training seed its mean over all of training
  (the area under the Figure 2 curve) and over the first 1,000 episodes, compared over seeds; and, where
  the runs took snapshots, as sample efficiency: the snapshots' greedy score on the selection episodes.
- **Claim 2** (Table 1): the agent with options collides less and succeeds more than the primitive
  agent (over seeds: Welch) and than each planner (paired: the same test episodes).

A verdict: *reproduced* (the claimed direction, p < 0.05), *reversed* (the other direction, p < 0.05)
or *not shown* (p >= 0.05). The probability of improvement (Agarwal et al. 2021, with its stratified-
bootstrap interval) is given beside the agent-against-agent tests.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from advdrive.core.files import write_text_atomic
from advdrive.evaluate import crossed, stats
from advdrive.experiment.reproduce import check_one_run
from advdrive.experiment.tables import read_curves_csv, read_evaluations, read_table1

ALPHA = 0.05
OURS = ("ours-p1", "ours-p3")
PLANNERS = ("p1", "p2", "p3")
EARLY_EPISODES = 1000  # claim 1 also on the first 1,000 training episodes alone


def claims(results_dir: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """Test the claims on ``results_dir`` (its ``table1.json``, ``evaluations.json``, ``figure2.csv``) and
    write ``claims.md`` and ``claims.json`` there, or in ``out`` (a folder: for a results folder one cannot
    write, such as a read-only copy)."""
    results_dir = Path(results_dir)
    out = results_dir if out is None else Path(out)
    table = read_table1(results_dir / "table1.json")
    check_one_run(results_dir, table)  # every input file is the one this table was made with
    evaluations = read_evaluations(results_dir / "evaluations.json")
    curves = _training_curves(results_dir / "figure2.csv")
    found = {"results": str(results_dir), "seeds": table.get("seeds"), "preset": _learner(table.get("preset", {})),
             "scenario": table.get("scenario"), "code": table.get("code"), "alpha": ALPHA,
             "claims": [*_claim1(curves), *_claim1_greedy(results_dir / "sample_efficiency.csv"),
                        *_claim2(evaluations)],
             "ahead_of_best_planner": ahead_of_best_planner(evaluations)}
    write_text_atomic(out / "claims.json", json.dumps(_json_safe(found), indent=2))
    write_text_atomic(out / "claims.md", markdown(found))
    return found


def against(results_dir: str | Path, other_dir: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """Each learned agent of ``results_dir`` against the same agent of ``other_dir`` (another learner: a
    decision interval, a preset) on the test episodes, collision and success: Welch over the training seeds,
    McNemar over the episode pairs beside it; refused unless both met the same episodes. Writes
    ``against-<other folder's name>.md`` and ``.json`` in ``results_dir`` (or ``out``)."""
    results_dir, other_dir = Path(results_dir), Path(other_dir)
    out = results_dir if out is None else Path(out)
    name = f"against-{other_dir.resolve().name}"
    _refuse_another_folder_of_the_same_name(out / f"{name}.json", other_dir)
    mine, theirs = (read_evaluations(Path(d) / "evaluations.json") for d in (results_dir, other_dir))
    rows = []
    for agent in (a for a in (*OURS, "primitive") if a in mine and a in theirs):
        if not stats.shared_episodes(mine[agent] + theirs[agent]):
            raise ValueError(f"{results_dir} and {other_dir}: {agent}'s test episodes are not the same ones; "
                             "compare outputs made on the same test episodes (the same --test-episodes)")
        for metric in ("collision", "success"):
            a, b = ([_ended_in(e, metric) for e in evs] for evs in (mine[agent], theirs[agent]))
            test = _without_spread(stats.compare_learners(a, b), a, b, planner=False)
            rows.append({"agent": agent, "metric": f"test {metric} %",
                         "ours": stats.describe([100 * x.mean() for x in a], stats.PERCENT),
                         "other": stats.describe([100 * y.mean() for y in b], stats.PERCENT),
                         **_test_fields(test), "mcnemar": test.get("mcnemar")})
    found = {"results": str(results_dir), "against": str(other_dir), "alpha": ALPHA, "rows": rows,
             "changes": _changes_against_primitive(mine, theirs)}
    write_text_atomic(out / f"{name}.json", json.dumps(_json_safe(found), indent=2))
    write_text_atomic(out / f"{name}.md", against_markdown(found))
    return found


def _refuse_another_folder_of_the_same_name(earlier: Path, other_dir: Path) -> None:
    """``against-<name>`` is named by the other folder's last part: an earlier comparison there with another
    folder of that name is refused (naming both), not overwritten."""
    if not earlier.is_file():
        return
    try:
        was = json.loads(earlier.read_text()).get("against")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        return  # not a comparison this wrote: it is replaced
    if isinstance(was, str) and Path(was).resolve() != other_dir.resolve():
        raise ValueError(f"{earlier} already compares with {was}, and {other_dir} has the same folder name "
                         f"({other_dir.resolve().name}): their comparisons would overwrite each other; rename one "
                         "of the two folders, or remove that file")


def _without_spread(test: dict[str, Any], mine: list[np.ndarray], theirs: list[np.ndarray],
                    planner: bool) -> dict[str, Any]:
    """Where the test over seeds has no p-value because the seeds have no spread (every seed the same value on
    each side, several seeds) yet the difference is not 0, the two-way bootstrap over the training seeds and the
    shared episodes (advdrive.evaluate.crossed) in its place: it can say that such a difference is shown. Any
    other test is kept as it is (McNemar's beside it stays)."""
    spread_unknown = len(mine) < 2 or (not planner and len(theirs) < 2)
    if np.isfinite(test["p"]) or spread_unknown or not np.isfinite(test["difference"]) or test["difference"] == 0:
        return test
    a = np.array(mine, dtype=float)
    if planner and len(theirs) == 1:
        found = crossed.compare_to_planner(a, np.asarray(theirs[0], dtype=float))
    else:
        found = crossed.compare_agents(a, np.array(theirs, dtype=float))
    return {"difference": found["difference"], "low": found["low"], "high": found["high"], "p": found["p"],
            "test": f"{found['test']}, as the seeds have no spread", "n": found["n"],
            **({"mcnemar": test["mcnemar"]} if "mcnemar" in test else {})}


def _ended_in(evaluation: dict[str, Any], outcome: str) -> np.ndarray:
    """Per test episode of one seed's evaluation, whether it ended in ``outcome``."""
    return np.array(evaluation["per_episode"]["outcome"]) == outcome


def _changes_against_primitive(mine: dict[str, list], theirs: dict[str, list]) -> list[dict[str, Any]]:
    """Whether an agent with options changes between the two outputs by more or less than primitive does
    (where the options help: say, at a finer decision interval): the interaction over the four groups of seeds."""
    rows = []
    for agent in (a for a in OURS if all(m in evs for m in (a, "primitive") for evs in (mine, theirs))):
        for metric in ("collision", "success"):
            rates = [[100 * np.mean(_ended_in(e, metric)) for e in evs[m]]
                     for m in ("primitive", agent) for evs in (mine, theirs)]
            test = stats.interaction_over_seeds(*rates)
            rows.append({"agent": agent, "metric": f"test {metric} %",
                         "primitive_change": float(np.mean(rates[0]) - np.mean(rates[1])),
                         "agent_change": float(np.mean(rates[2]) - np.mean(rates[3])), **_test_fields(test)})
    return rows


def against_markdown(found: dict[str, Any]) -> str:
    lines = [f"# `{found['results']}` against `{found['against']}`", "",
             "Each agent against the same agent of the other output, on the same test episodes: means over training "
             "seeds [95% t interval], the difference [Welch 95% interval] and Welch's p over seeds, the exact "
             f"McNemar p over the episode pairs beside it; lower or higher at p < {ALPHA}.", "",
             "| agent | metric | this | other | difference | Welch p | McNemar p | at p < 0.05 |",
             "|---|---|---|---|---|---:|---:|---|"]
    for r in found["rows"]:
        low, high = r["interval"]
        shown = "not shown" if not np.isfinite(r["p"]) or r["p"] >= ALPHA else (
            "lower" if r["difference"] < 0 else "higher")
        mcnemar = f"{r['mcnemar']['p']:.2g}" if r.get("mcnemar") else "—"
        lines.append(f"| {r['agent']} | {r['metric']} | {stats.format_mean(r['ours'])} | "
                     f"{stats.format_mean(r['other'])} | {r['difference']:+.1f} {_interval(low, high)} | "
                     f"{_p(r['p'])} | {mcnemar} | **{shown}** |")
    if found.get("changes"):
        lines += ["", "## Each agent's change against primitive's", "",
                  "From the other output to this one: primitive's change minus the agent's, in points, with the "
                  "t-test of this interaction over the four groups of training seeds (Welch-Satterthwaite df). "
                  "Positive on collisions (negative on success): primitive loses more than the agent does.", "",
                  "| agent | metric | primitive's change | agent's change | primitive's minus the agent's | p |",
                  "|---|---|---:|---:|---|---:|"]
        for r in found["changes"]:
            low, high = r["interval"]
            lines.append(f"| {r['agent']} | {r['metric']} | {r['primitive_change']:+.1f} | {r['agent_change']:+.1f} | "
                         f"{r['difference']:+.1f} {_interval(low, high)} | {_p(r['p'])} |")
    return "\n".join(lines) + "\n"


def verdict(difference: float, p: float, better: int) -> str:
    """``better`` is +1 where a higher value is the claim (success), -1 where lower is (collision)."""
    if not np.isfinite(p) or p >= ALPHA:
        return "not shown"
    return "reproduced" if difference * better > 0 else "reversed"


def training_collision(blocks: list[tuple[int, float]], upto: int | None = None) -> float:
    """Claim 1's measure of one training seed, in %: the mean collision rate of its blocks of training episodes
    (``(episodes so far, collision rate of the block)``, Figure 2's points), over all of training (the area under
    its curve) or over the blocks that end within the first ``upto`` episodes (``advdrive confirm`` too)."""
    return 100 * np.mean([c for e, c in blocks if upto is None or e <= upto])


def _claim1(curves: dict[str, dict[int, list[tuple[int, float]]]]) -> list[dict[str, Any]]:
    out = []
    for ours in (a for a in OURS if a in curves and "primitive" in curves):
        for span, upto in (("over all of training", None), (f"over the first {EARLY_EPISODES:,} episodes",
                                                               EARLY_EPISODES)):
            per_seed = {agent: [training_collision(blocks, upto) for blocks in curves[agent].values()]
                        for agent in (ours, "primitive")}
            test = stats.compare_over_seeds(per_seed[ours], per_seed["primitive"])
            out.append({"claim": 1, "statement": "learns faster: lower training collision rate (per 50 episodes)",
                        "comparison": f"{ours} vs primitive", "metric": f"training collision % {span}",
                        "ours": stats.describe(per_seed[ours], stats.PERCENT),
                        "other": stats.describe(per_seed["primitive"], stats.PERCENT),
                        **_test_fields(test), "verdict": verdict(test["difference"], test["p"], -1),
                        "probability_of_improvement": _poi([-v for v in per_seed[ours]],
                                                           [-v for v in per_seed["primitive"]])})
    return out


def _claim1_greedy(path: Path) -> list[dict[str, Any]]:
    """Claim 1 as sample efficiency: each seed's greedy score (success % - collision % on the selection
    episodes) averaged over its snapshots, i.e. the area under the sample-efficiency curve, over all of
    training and over the snapshots of the first 1,000 episodes (runs with checkpoint selection only)."""
    if not path.is_file():
        return []
    scores = _read_sample_efficiency(path)
    out = []
    for ours in (a for a in OURS if a in scores and "primitive" in scores):
        for span, upto in (("over all of training", None), (f"over the first {EARLY_EPISODES:,} episodes",
                                                               EARLY_EPISODES)):
            per_seed = {agent: [np.mean([v for e, v in points if upto is None or e <= upto])
                                for points in scores[agent].values()] for agent in (ours, "primitive")}
            test = stats.compare_over_seeds(per_seed[ours], per_seed["primitive"])
            out.append({"claim": 1, "statement": "learns faster: a higher greedy score of the snapshots",
                        "comparison": f"{ours} vs primitive", "metric": f"greedy success - collision % {span}",
                        "ours": stats.describe(per_seed[ours]), "other": stats.describe(per_seed["primitive"]),
                        **_test_fields(test), "verdict": verdict(test["difference"], test["p"], 1),
                        "probability_of_improvement": _poi(per_seed[ours], per_seed["primitive"])})
    return out


def _read_sample_efficiency(path: Path) -> dict[str, dict[int, list[tuple[int, float]]]]:
    """``sample_efficiency.csv``: agent -> seed index -> [(training episodes, greedy score)], a score being a
    success % minus a collision %, in [-100, 100]; one line naming the file and line for anything else."""
    scores: dict = defaultdict(lambda: defaultdict(list))
    line = 1
    try:
        with path.open(encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f):
                line += 1
                agent, seed, episodes, score = (row["agent"], int(row["seed_index"]), int(row["episodes"]),
                                                float(row["score"]))
                if not agent or seed < 0 or episodes < 0:
                    raise ValueError("an agent, and a seed index and episode count >= 0, are needed")
                if not (np.isfinite(score) and -100.0 <= score <= 100.0):
                    raise ValueError(f"a score (success % - collision %) must be in [-100, 100], got {score}")
                scores[agent][seed].append((episodes, score))
    except OSError as err:
        raise ValueError(f"{path}: cannot read it ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a sample-efficiency file (a byte that is not UTF-8 at {err.start})") from None
    except (KeyError, TypeError, ValueError, csv.Error) as err:
        raise ValueError(f"{path}, line {line}: not a sample-efficiency row (agent, seed_index, episodes, score: "
                         f"{str(err) or type(err).__name__})") from None
    return scores


def _claim2(evaluations: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    return [row for ours in OURS if ours in evaluations
            for other in ("primitive", *PLANNERS) if other in evaluations
            for row in _test_rows(evaluations, ours, other)]


def _test_rows(evaluations: dict[str, list[dict[str, Any]]], ours: str, other: str) -> list[dict[str, Any]]:
    """``ours`` against ``other`` on the test episodes, collision and success: paired where the episodes
    are shared (against a planner: a t-test over our seeds of the per-seed differences; against a learner:
    over seeds, with McNemar over the episode pairs beside it)."""
    out = []
    for metric, better in (("collision", -1), ("success", 1)):
        mine = [_ended_in(e, metric) for e in evaluations[ours]]
        theirs = [_ended_in(e, metric) for e in evaluations[other]]
        row = {"claim": 2, "statement": f"{'fewer collisions' if better < 0 else 'more successes'} than "
               f"{other} at test", "comparison": f"{ours} vs {other}", "metric": f"test {metric} %",
               "ours": stats.describe([100 * m.mean() for m in mine], stats.PERCENT),
               "other": stats.describe([100 * t.mean() for t in theirs], stats.PERCENT)}
        shared = stats.shared_episodes(evaluations[ours] + evaluations[other])
        if other in PLANNERS and shared:
            test = stats.compare_paired(mine, theirs)  # a planner is one run; every seed met its episodes
            test = _without_spread(test, mine, theirs, planner=True)
        elif other in PLANNERS:  # results made before episodes were paired (no per-episode seeds)
            test = stats.compare_to_rate([100 * m.mean() for m in mine], 100 * np.mean(theirs))
        elif shared:
            test = _without_spread(stats.compare_learners(mine, theirs), mine, theirs, planner=False)
        else:
            test = stats.compare_over_seeds([100 * m.mean() for m in mine], [100 * t.mean() for t in theirs])
        if "mcnemar" in test:
            row["mcnemar"] = test["mcnemar"]
        if other not in PLANNERS:
            row["probability_of_improvement"] = _poi([better * 100 * m.mean() for m in mine],
                                                     [better * 100 * t.mean() for t in theirs])
        out.append({**row, **_test_fields(test), "verdict": verdict(test["difference"], test["p"], better)})
    return out


def best_planner(evaluations: dict[str, list[dict[str, Any]]]) -> str | None:
    """The planner with the highest success % minus collision % on the test episodes."""
    def score(planner: str) -> float:
        outcomes = np.concatenate([e["per_episode"]["outcome"] for e in evaluations[planner]])
        return float(np.mean(outcomes == "success") - np.mean(outcomes == "collision"))
    planners = [p for p in PLANNERS if p in evaluations]
    return max(planners, key=score) if planners else None


def ahead_of_best_planner(evaluations: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Every learned agent, the primitive one too, against the best planner on both metrics (the target: a
    learned agent ahead of it on collision and success, each significant by a paired test)."""
    planner = best_planner(evaluations)
    out = []
    for agent in (a for a in (*OURS, "primitive") if a in evaluations and planner):
        rows = _test_rows(evaluations, agent, planner)
        out.append({"agent": agent, "planner": planner, "rows": rows,
                    "ahead": all(r["verdict"] == "reproduced" for r in rows)})
    return out


def _test_fields(test: dict[str, Any]) -> dict[str, Any]:
    return {"test": test["test"], "difference": test["difference"], "interval": [test["low"], test["high"]],
            "p": test["p"], **({"p_permutation": test["p_permutation"]} if "p_permutation" in test else {})}


def _poi(a: list[float], b: list[float]) -> dict[str, Any] | None:
    """The probability of improvement P(a > b) with its stratified-bootstrap 95% interval (advdrive.evaluate.stats)."""
    return stats.probability_of_improvement_interval(a, b) if len(a) > 1 and len(b) > 1 else None


def _learner(preset: dict[str, Any]) -> str | None:
    """The preset's name, with the --hp overrides on top of it if there were any."""
    hp = preset.get("hp") or {}
    if not hp or preset.get("name") is None:
        return preset.get("name")
    return f"{preset['name']} with --hp {' '.join(f'{k}={v}' for k, v in sorted(hp.items()))}"


def markdown(found: dict[str, Any]) -> str:
    code = found.get("code") or {}
    lines = [f"# The paper's claims on `{found['results']}`", "",
             f"{found['seeds']} training seed(s) per agent, preset {found['preset'] or '(not recorded)'}; results made "
             f"by {_made_by(code)}. Each row: our mean over seeds "
             "[95% t interval], the other's, the difference [95% interval], the test and its p-value (— where there "
             f"is no test: one seed, or the same value in every seed); verdict at p < {ALPHA}.", "",
             "| claim | comparison | metric | ours | other | difference | test | p | verdict |",
             "|---:|---|---|---|---|---|---|---:|---|"]
    lines += [_row(c) for c in found["claims"]]
    ahead = found.get("ahead_of_best_planner") or []
    if ahead:
        lines += ["", f"## Each learned agent against the best planner ({ahead[0]['planner'].upper()}, the highest "
                  "success - collision on these test episodes)", "",
                  "Ahead means both rows reproduced: fewer collisions and more successes, each at p < "
                  f"{ALPHA} by the paired test.", "",
                  "| agent | collision %: agent / planner, difference, p | success %: agent / planner, difference, p "
                  "| ahead on both |", "|---|---|---|---|"]
        for a in ahead:
            cells = [f"{stats.format_mean(r['ours'])} / {stats.format_mean(r['other'])}, {r['difference']:+.1f} "
                     f"{_interval(*r['interval'])}, p = {_p(r['p'])}" for r in a["rows"]]
            lines.append(f"| {a['agent']} | {cells[0]} | {cells[1]} | **{'yes' if a['ahead'] else 'no'}** |")
    return "\n".join(lines) + "\n"


def _row(c: dict[str, Any]) -> str:
    low, high = c["interval"]
    extra = f"; McNemar p = {c['mcnemar']['p']:.2g}" if "mcnemar" in c else ""
    poi = c.get("probability_of_improvement")
    if poi:
        extra += f"; P(improvement) = {poi['value']:.2f} [{poi['interval'][0]:.2f}, {poi['interval'][1]:.2f}]"
    return (f"| {c['claim']} | {c['comparison']} | {c['metric']} | {stats.format_mean(c['ours'])} | "
            f"{stats.format_mean(c['other'])} | {c['difference']:+.1f} {_interval(low, high)} | "
            f"{c['test']}{extra} | {_p(c['p'])} | **{c['verdict']}** |")


def _interval(low: float | None, high: float | None) -> str:
    """A difference's interval for a table; "[—]" where there is none (one seed, or no spread and no test)."""
    if low is None or high is None or not (np.isfinite(low) and np.isfinite(high)):
        return "[—]"
    return f"[{low:+.1f}, {high:+.1f}]"


def _p(p: float) -> str:
    """A p-value for a table; "—" where there is no test (one seed, or the same value in every seed)."""
    return f"{p:.2g}" if np.isfinite(p) else "—"


def _made_by(code: dict[str, Any]) -> str:
    if not code.get("commit"):
        return "code that did not record its version (before issue 18)"
    local = " with local changes" if code.get("dirty") else ""
    return f"advdrive {code['package']}, commit {code['commit'][:10]}{local}"


def _json_safe(obj: Any) -> Any:
    """NaN (no interval, no test: one seed, or no variation) as JSON's null."""
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    return obj


def _training_curves(path: Path) -> dict[str, dict[int, list[tuple[int, float]]]]:
    """agent -> seed -> [(training episodes so far, collision rate of the block of 50)]."""
    curves: dict = defaultdict(lambda: defaultdict(list))
    for row in read_curves_csv(path):
        curves[row["agent"]][row["seed"]].append((row["episodes"], row["collision_rate"]))
    return curves
