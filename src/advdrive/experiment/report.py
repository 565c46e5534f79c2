"""A sweep's summary: per method and scenario, statistics over seeds (``summary.md``, ``.csv``, ``.json``),
collision and success against the adversaries' lane-change probability (``robustness.png``) and the
learners' training curves with bands over seeds (``learning_curves.png``, ``.csv``).

Per seed, a metric is taken over that seed's test episodes (a rate in %, or the mean speed); across
seeds we report the mean with its 95% Student t interval and the IQM (:mod:`advdrive.evaluate.stats`).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from advdrive.core.files import save_figure_atomic, write_text_atomic
from advdrive.evaluate import stats
from advdrive.experiment.jobs import JobSpec, methods_allowed
from advdrive.experiment.runner import read_result

METRICS = ("collision", "success", "speed", "safety", "timeout")
LABELS = {"collision": "collision %", "success": "success %", "speed": "avg. speed km/h", "safety": "safety %",
          "timeout": "timeout %"}


def _groups(specs: Sequence[JobSpec]) -> list[tuple[str, float]]:
    order = {m: i for i, m in enumerate(methods_allowed())}
    return sorted({(s.method, s.adversary_prob) for s in specs}, key=lambda g: (order[g[0]], g[1]))


Results = dict[str, "dict[str, Any] | None"]  # job id -> its result, None where it has none


def load_results(out: Path, specs: Sequence[JobSpec]) -> Results:
    return {s.id: read_result(out, s) for s in specs}


def summarise(specs: Sequence[JobSpec], results: Results) -> dict[str, Any]:
    """Statistics over seeds for each (method, probability) of ``specs``, from the results present."""
    rows = []
    for method, prob in _groups(specs):
        mine = [s for s in specs if (s.method, s.adversary_prob) == (method, prob) and results[s.id] is not None]
        per_seed = [stats.seed_metrics(results[s.id]["evaluation"]) for s in mine]
        rows.append({"method": method, "adversary_prob": prob, "seeds": [s.seed for s in mine],
                     "test_episodes": sorted({s.test_episodes for s in mine}),
                     "train_episodes": sorted({s.train_episodes for s in mine}),
                     **{m: stats.describe([v[m] for v in per_seed], None if m == "speed" else stats.PERCENT)
                        for m in METRICS}})
    return {"statistics": {"over": "seeds", "confidence": stats.CONFIDENCE, "mean_interval": "Student t",
                           "iqm_interval": "percentile bootstrap", "resamples": stats.RESAMPLES,
                           "bootstrap_seed": stats.BOOTSTRAP_SEED,
                           "iqm": "mean after dropping floor(n/4) seeds at each end (rliable / scipy trim_mean)"},
            "rows": rows, "missing": [s.id for s in specs if results[s.id] is None]}


def restate(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary written with earlier statistics, restated from its per-seed values (nothing rerun)."""
    rows = [{**row, **{m: stats.describe(row[m]["per_seed"], None if m == "speed" else stats.PERCENT)
                       for m in METRICS if m in row}} for row in summary["rows"]]
    fresh = summarise([], {})
    return {**summary, "statistics": fresh["statistics"], "rows": rows}


def summary_markdown(summary: dict[str, Any]) -> str:
    def cell(d: dict[str, Any]) -> str:
        if d["n"] == 0:
            return "—"
        return f"{stats.format_mean(d)} · {d['iqm']:.1f}"

    lines = ["Per method and adversary lane-change probability p, over seeds: mean [95% Student t interval] · IQM. "
             "Each seed's value is over its own held-out test episodes (see docs/sweeps.md).", "",
             "| method | p | seeds | " + " | ".join(LABELS[m] for m in METRICS) + " |",
             "|---|---:|---:|" + "---|" * len(METRICS)]
    for row in summary["rows"]:
        lines.append(f"| {row['method']} | {row['adversary_prob']:g} | {len(row['seeds'])} | "
                     + " | ".join(cell(row[m]) for m in METRICS) + " |")
    if summary["missing"]:
        lines += ["", f"Missing (failed or not run): {', '.join(summary['missing'])}."]
    return "\n".join(lines) + "\n"


def summary_csv(summary: dict[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["method", "adversary_prob", "metric", "seeds", "mean", "mean_low95", "mean_high95", "iqm",
                "iqm_low95", "iqm_high95"])
    for row in summary["rows"]:
        for m in METRICS:
            d = row[m]
            w.writerow([row["method"], row["adversary_prob"], m, d["n"]]
                       + ["" if d[k] is None else f"{d[k]:.4f}"
                          for k in ("mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high")])
    return buf.getvalue()


# ---- figures -----------------------------------------------------------------------------------
def pyplot():
    """matplotlib's pyplot on the Agg backend: figures are drawn to files, on machines without a display."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def method_colours(methods: list[str]) -> dict[str, str]:
    """Each method's colour, from its place among all methods, so it is the same in every figure."""
    palette = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:orange", "tab:brown", "tab:gray")
    return {m: palette[i % len(palette)] for i, m in enumerate(methods_allowed()) if m in methods}


def robustness_figure(summary: dict[str, Any], path: Path) -> None:
    """Collision and success against p: a line per method (mean over seeds), a band for its 95% interval;
    where the rows hold learners at several decision intervals, a line style per interval."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.5, 4), layout="constrained")
    lines = list(dict.fromkeys((r["method"], r.get("decision_interval")) for r in summary["rows"]))
    colours = method_colours([method for method, _ in lines])
    intervals = sorted({i for _, i in lines if i is not None}, reverse=True)
    styles = dict(zip(intervals, ("o-", "s--", "^:", "v-."), strict=False))
    for method, interval in lines:
        rows = [r for r in summary["rows"] if (r["method"], r.get("decision_interval")) == (method, interval)
                and r["collision"]["n"]]
        p = [r["adversary_prob"] for r in rows]
        label = method if len(intervals) < 2 or interval is None else f"{method}, {16 * interval} ms"
        for ax, metric in zip(axes, ("collision", "success"), strict=True):
            mean = [r[metric]["mean"] for r in rows]
            ax.plot(p, mean, styles.get(interval, "o-"), color=colours[method], label=label)
            ax.fill_between(p, [_or_nan(r[metric]["mean_low"]) for r in rows],
                            [_or_nan(r[metric]["mean_high"]) for r in rows],
                            color=colours[method], alpha=0.15, lw=0)
    for ax, metric in zip(axes, ("collision", "success"), strict=True):
        ax.set(xlabel="adversary lane-change probability per step", ylabel=LABELS[metric],
               title=f"{metric.capitalize()} (mean over seeds, 95% t interval)")
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper", fontsize=8)  # off the lines
    save_figure_atomic(fig, path)


def curve_rows(specs: Sequence[JobSpec], results: Results) -> list[dict[str, Any]]:
    """Per learner, probability and block of training episodes: collision rate over seeds."""
    rows = []
    for method, prob in _groups([s for s in specs if s.learns]):
        mine = [results[s.id] for s in specs if (s.method, s.adversary_prob) == (method, prob)]
        curves = [{c["episodes"]: 100.0 * c["collision_rate"] for c in r["curve"]} for r in mine if r and r["curve"]]
        for episodes in sorted(set().union(*curves)) if curves else []:
            values = [c[episodes] for c in curves if episodes in c]
            low, high = stats.mean_interval(values)
            rows.append({"method": method, "adversary_prob": prob, "episodes": episodes, "seeds": len(values),
                         "collision_mean": float(np.mean(values)), "collision_low95": low,
                         "collision_high95": high})
    return rows


def learning_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """One panel per probability: each learner's collision rate per block, mean over seeds with a 95% band."""
    plt = pyplot()
    probs = sorted({r["adversary_prob"] for r in rows})
    fig, axes = plt.subplots(1, len(probs), figsize=(4.5 * len(probs), 3.8), squeeze=False, sharey=True,
                             constrained_layout=True)
    colours = method_colours(list({r["method"] for r in rows}))
    for ax, prob in zip(axes[0], probs, strict=True):
        for method in colours:
            mine = [r for r in rows if r["method"] == method and r["adversary_prob"] == prob]
            if not mine:
                continue
            x = [r["episodes"] for r in mine]
            ax.plot(x, [r["collision_mean"] for r in mine], color=colours[method], lw=1.5, label=method)
            ax.fill_between(x, [r["collision_low95"] for r in mine], [r["collision_high95"] for r in mine],
                            color=colours[method], alpha=0.2, lw=0)
        ax.set(title=f"p = {prob:g}", xlabel="training episodes")
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0][0].set_ylabel("collision % per block of training episodes")
    fig.suptitle("Learning curves: mean over seeds, 95% t band")
    save_figure_atomic(fig, path)


def write_summary(out_dir: str | Path, specs: Sequence[JobSpec]) -> dict[str, Any]:
    """Write every summary file of the sweep from the results present; returns the summary, with ``figures``
    added (after ``summary.json`` is written): the names of the figures and curve files written this time."""
    out = Path(out_dir)
    results = load_results(out, specs)
    summary = summarise(specs, results)
    write_text_atomic(out / "summary.md", summary_markdown(summary))
    write_text_atomic(out / "summary.csv", summary_csv(summary))
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
    figures = []
    if any(r["collision"]["n"] for r in summary["rows"]):
        robustness_figure(summary, out / "robustness.png")
        figures.append("robustness.png")
    curves = curve_rows(specs, results)
    if curves:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(curves[0]))
        w.writeheader()
        w.writerows(curves)
        write_text_atomic(out / "learning_curves.csv", buf.getvalue())
        learning_figure(curves, out / "learning_curves.png")
        figures += ["learning_curves.png", "learning_curves.csv"]
    return {**summary, "figures": figures}


def _or_nan(value: float | None) -> float:
    return float("nan") if value is None else value
