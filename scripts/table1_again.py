#!/usr/bin/env python3
"""Write reproduce output folders' Table 1 again (table1.md, .csv, .json) from their committed evaluations.

    .venv/bin/python scripts/table1_again.py results/full results/headline/interval8-p0.01 ...   # from the root

For a change in how Table 1 is computed or printed, in folders whose training runs are not kept: only the
``methods`` of table1.json is computed again, from evaluations.json (or .gz), every test episode of every run;
its other keys (the preset, the runs' code, the inputs' digests, the wall times) stay as they are, since nothing
runs again. With the code that wrote a folder, the three files come out byte for byte as they were.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from advdrive.core.files import write_text_atomic
from advdrive.evaluate.evaluation import EvaluationResult
from advdrive.experiment.tables import Budget, read_evaluations, read_table1, table1, table1_csv, table1_markdown


def again(folder: Path) -> None:
    table = read_table1(folder / "table1.json")
    evaluations = read_evaluations(folder / "evaluations.json")
    budget = Budget(table["budget"], table["train_episodes"], table["test_episodes"])
    evals = {m: [EvaluationResult.from_dict(e) for e in runs] for m, runs in evaluations.items()}
    fresh = table1(evals, table["methods"].get("human"), budget)
    table["methods"] = fresh["methods"]
    write_text_atomic(folder / "table1.md", table1_markdown(table))
    write_text_atomic(folder / "table1.csv", table1_csv(table))
    write_text_atomic(folder / "table1.json", json.dumps(table, indent=2))


def main(folders: list[str]) -> int:
    if not folders:
        print(__doc__, file=sys.stderr)
        return 2
    for folder in map(Path, folders):
        again(folder)
        print(f"wrote {folder}/table1.md, .csv and .json")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
