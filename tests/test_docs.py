"""The README's verdict block, the links of README.md and docs/*.md, LICENSE and CITATION.cff.

The verdict block is delimited by ``<!-- verdict -->`` ... ``<!-- /verdict -->``. Every number in its table must
be printed verbatim by its column's source: the paper's Table 1 (below) for the "paper (...)" column, the family
table of the confirmatory study (``results/confirm/issue36/confirmation.md``, up to its Table 1 section, which
prints the paper's figures beside ours) for the others.
"""

import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CONFIRMATION = ROOT / "results" / "confirm" / "issue36" / "confirmation.md"
PAPER_TITLE = "Single-step Options for Adversary Driving"

# Sakib, Yao, Zhang, Jui (2019), Section 3 "Experiment", Table 1 (\label{table:testing}, discussed in 3.3
# "Results"): the adversary lane-changing task, per method: collision %, success %, avg. speed (km/h).
PAPER_TABLE1 = {
    "ours-p1": {"collision": "2.1", "success": "85.0", "speed": "54.7"},
    "ours-p3": {"collision": "2.4", "success": "81.3", "speed": "51.5"},
    "primitive": {"collision": "6.0", "success": "70.1", "speed": "57.6"},
    "human": {"collision": "16.0", "success": "79.2", "speed": "48.0"},
    "p1": {"collision": "14.2", "success": "69.4", "speed": "55.2"},
    "p2": {"collision": "11.6", "success": "69.6", "speed": "54.1"},
    "p3": {"collision": "9.9", "success": "71.7", "speed": "58.0"},
}
PAPER_NUMBERS = {v for row in PAPER_TABLE1.values() for v in row.values()}

# A number: not part of a name (P1, ours-p3, interval8-p0.01), with thousands commas and an exponent allowed.
NUMBER = re.compile(r"(?<![\w.\-])[-+]?\d+(?:,\d{3})*(?:\.\d+)?(?:e[-+]?\d+)?(?!\w|\.\d)")
INTERVAL = re.compile(r"[-+]?\d+(?:\.\d+)? \[[-+]?\d+(?:\.\d+)?, [-+]?\d+(?:\.\d+)?\]")
# Names of things that hold a digit but are no figure: "Table 1", "Figure 2", "claim 1", a row's "1:".
LABEL = re.compile(r"\b(?:Table|Figure|Fig\.|claim|Section|Sec\.)\s+\d+(?:\.\d+)*|^\|?\s*\d+:", re.MULTILINE)


def verdict_block(text: str) -> str:
    start, end = text.find("<!-- verdict -->"), text.find("<!-- /verdict -->")
    assert 0 <= start < end, "README.md has no <!-- verdict --> ... <!-- /verdict --> block"
    return text[start + len("<!-- verdict -->"):end]


def numbers(text: str) -> list[str]:
    return NUMBER.findall(LABEL.sub(" ", text))


def our_text() -> str:
    """The study's family table: its Table 1 section also prints the paper's figures, which are not ours."""
    return CONFIRMATION.read_text().split("\n## Table 1")[0]


def unsourced(block: str, ours: str) -> list[str]:
    """The figures of the table in ``block`` that their column's source does not print verbatim.

    A column whose header starts with "paper (" takes its numbers from ``PAPER_TABLE1``; every other column from
    ``ours``, the text of our result files, where each interval "x [lo, hi]" must appear whole. A figure in
    parentheses in ``ours`` (a paper's figure printed beside ours) does not count as ours.
    """
    ours = re.sub(r"\(\s*[-+]?\d+(?:\.\d+)?\s*\)", " ", ours)
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in block.splitlines()
            if line.strip().startswith("|") and not re.fullmatch(r"[|\s:-]+", line.strip())]
    assert rows, "the verdict block holds no table"
    header, our_numbers, missing = rows[0], set(numbers(ours)), []
    for row in rows[1:]:
        assert len(row) == len(header), f"a verdict row has {len(row)} cells, the header {len(header)}: {row}"
        for head, cell in zip(header, row, strict=True):
            if head.lower().startswith("paper ("):
                missing += [f"{n} (paper)" for n in numbers(cell) if n not in PAPER_NUMBERS]
                missing += [f"{iv} (paper)" for iv in INTERVAL.findall(cell)]
            else:
                missing += [n for n in numbers(cell) if n not in our_numbers]
                missing += [iv for iv in INTERVAL.findall(cell) if iv not in ours]
    return missing


def test_verdict_block_sits_on_the_first_screen():
    lines = README.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if "<!-- /verdict -->" in line)
    assert end < 45, f"the verdict block ends on line {end + 1}, past the README's first screen"
    head = "\n".join(lines[:end])
    assert "make run" in head and "make test" in head


def test_every_number_of_the_verdict_block_is_in_its_sources():
    block = verdict_block(README.read_text())
    found = numbers(block)
    assert len(found) >= 30, f"the verdict block holds only {len(found)} numbers: is it the table?"
    missing = unsourced(block, our_text())
    assert not missing, f"numbers in README's verdict block that {CONFIRMATION.relative_to(ROOT)} " \
                        f"(our columns) or the paper's Table 1 (its column) do not print: {missing}"


GOOD_ROW = "| claim 2 | 2.1 vs P3 9.9 | 7.9 [5.8, 9.9] vs P3 11.4 [9.4, 13.4] | adjusted p = 0.69 |"


@pytest.mark.parametrize("row", [
    GOOD_ROW.replace("7.9 [5.8, 9.9]", "8.0 [5.8, 9.9]"),  # a wrong mean
    GOOD_ROW.replace("13.4]", "13.7]"),  # a wrong bound (13.7 is printed elsewhere, the interval is not)
    GOOD_ROW.replace("0.69", "0.68"),  # a wrong p-value
    GOOD_ROW.replace("2.1 vs", "2.2 vs"),  # a figure the paper does not print
    GOOD_ROW.replace("2.1 vs", "7.9 vs"),  # ours in the paper's column
    GOOD_ROW.replace("P3 11.4 [9.4, 13.4]", "P3 71.7"),  # the paper's (success) figure in our column
])
def test_the_number_check_catches_a_wrong_figure(row):
    header = "| paper's claim | paper (Table 1) | ours (confirmation.md) | Holm-adjusted p-value |\n|---|---|---|---|\n"
    ours = our_text()
    assert not unsourced(header + GOOD_ROW, ours)
    assert unsourced(header + row, ours), f"{row!r} passed the check"


def _markdown_files() -> list[Path]:
    return [README, *sorted((ROOT / "docs").glob("*.md"))]


def _relative_links(text: str) -> list[str]:
    text = re.sub(r"```.*?```", "", text, flags=re.DOTALL)  # code blocks and spans hold no links
    text = re.sub(r"`[^`\n]*`", "", text)
    targets = re.findall(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", text)
    targets += re.findall(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", text, flags=re.MULTILINE)
    return [t for t in targets if not re.match(r"[a-zA-Z][a-zA-Z0-9+.-]*:", t) and not t.startswith("#")]


@pytest.mark.parametrize("doc", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    broken = [t for t in _relative_links(doc.read_text())
              if not (doc.parent / t.split("#")[0].split("?")[0]).exists()]
    assert not broken, f"{doc.relative_to(ROOT)} links to files that do not exist: {broken}"


def test_the_link_check_sees_links():
    text = "[a](docs/x.md) ![b](img/y.png \"t\") [c](https://e.org) [d](#here) `[e](no.md)`\n[f]: ref/z.md\n"
    assert _relative_links(text) == ["docs/x.md", "img/y.png", "ref/z.md"]
    assert "docs/usage.md" in _relative_links(README.read_text())


def test_license_is_mit():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "Copyright (c) 2026 the advdrive authors" in text


def test_citation_cff_parses_and_names_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert cff["type"] == "software" and str(cff["version"]) == "0.1.0"
    paper = cff["preferred-citation"]
    assert paper["type"] == "conference-paper" and paper["title"] == PAPER_TITLE and paper["year"] == 2019
    assert [a["family-names"] for a in paper["authors"]] == ["Sakib", "Yao", "Zhang", "Jui"]
    assert paper["conference"]["name"] == "NeurIPS 2019 Workshop on Machine Learning for Autonomous Driving"
    for folder in (ROOT / "shared" / "paper", ROOT.parent / "shared" / "paper"):  # the paper's source, if here
        for tex in folder.glob("*.tex"):
            assert f"\\title{{{PAPER_TITLE}}}" in tex.read_text()


def test_the_results_page_is_short_and_copies_its_confirmatory_intervals_from_the_study():
    page = (ROOT / "docs" / "results.md").read_text()
    assert len(page.splitlines()) < 200, "docs/results.md is the short page: under 200 lines"
    confirmatory = page.split("## What the exploration found")[0]
    study = CONFIRMATION.read_text()
    copied = INTERVAL.findall(confirmatory)
    assert len(copied) >= 40, f"only {len(copied)} intervals before the exploratory section: is the table there?"
    missing = [iv for iv in copied if iv not in study]
    assert not missing, f"intervals on docs/results.md that {CONFIRMATION.relative_to(ROOT)} does not print: {missing}"
