"""Copy the selected models of a ``reproduce`` run into the package as pretrained models
(``src/advdrive/data/pretrained/<agent>/seed<s>/``, loadable as ``--checkpoint pretrained:<agent>/seed<s>``):
each run's ``selected.safetensors`` (or its last ``checkpoint/model.safetensors``), ``config.json``,
``selection.json`` and test ledger, and its per-episode test results from the reproduce output
(``test.json``, from ``evaluations.json``), which ``tests/test_pretrained.py`` re-evaluates bit for bit; and
``checksums.json``, the SHA-256 of every shipped model's weights, checked when one is loaded by name.

    .venv/bin/python scripts/publish_pretrained.py RUNS_FOLDER RESULTS_DIR [--agents ours-p1,ours-p3,primitive]

RUNS_FOLDER is the reproduce's sweep folder (e.g. ``runs/rerun18/full-tuned``, its runs in
``runs/<agent>/p<prob>/seed<s>/`` below it), RESULTS_DIR its ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from advdrive.agents.checkpoint import resolve_model_file
from advdrive.core.files import write_text_atomic
from advdrive.core.pretrained import PRETRAINED_DIR, write_checksums
from advdrive.experiment.jobs import JobSpec
from advdrive.experiment.runner import run_path
from advdrive.experiment.tables import read_results_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path)
    parser.add_argument("results", type=Path)
    parser.add_argument("--agents", default="ours-p1,ours-p3,primitive")
    args = parser.parse_args()
    evaluations = read_results_json(args.results / "evaluations.json")  # or its committed .gz
    table = json.loads((args.results / "table1.json").read_text())
    published = []
    for agent in args.agents.split(","):
        for seed, evaluation in enumerate(evaluations[agent]):
            run = run_path(args.runs, JobSpec(agent, seed, table["scenario"]["adversary_lane_change_prob"], 1))
            target = PRETRAINED_DIR / agent / f"seed{seed}"
            target.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(resolve_model_file(run), target / "selected.safetensors")
            for name in ("config.json", "selection.json", "test-reads.jsonl"):
                if (run / name).is_file():
                    shutil.copyfile(run / name, target / name)
            test = {k: evaluation[k] for k in ("policy", "episodes", "seed", "split", "config", "per_episode", "rates",
                                               "code") if k in evaluation}
            write_text_atomic(target / "test.json", json.dumps(test))
            published.append(f"{agent}/seed{seed}")
    lines = ["# Pretrained models", "",
             f"The selected weights of `{args.runs}` (results: `{args.results}`), published by "
             "`scripts/publish_pretrained.py`. Load one with `--checkpoint pretrained:<agent>/seed<s>`.", "",
             f"- preset: {table.get('preset', {}).get('name')}; adversary lane-change probability "
             f"{table['scenario']['adversary_lane_change_prob']}; training seeds 0..{table['seeds'] - 1}",
             f"- code: {table.get('code')}",
             f"- test episodes in each `test.json`: {table['episodes']['count']} from env seed "
             f"{table['episodes']['first_seed']} (paired)", "",
             *[f"- `{name}`" for name in published]]
    write_text_atomic(PRETRAINED_DIR / "MODELS.md", "\n".join(lines) + "\n")
    write_checksums()  # each model's weights' SHA-256, checked when it is loaded by name
    print(f"published {len(published)} models to {PRETRAINED_DIR}")


if __name__ == "__main__":
    main()
