"""docs/RESULTS.md is the page experiments/results_page.py builds from the committed jobs (make results)."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))

import results_page  # noqa: E402


def test_rows_with_fewer_runs_than_trials_show_a_dash_and_keep_their_value():
    table = "\n".join([
        "| scene | runs | Comp ratio (%) | GT collisions | call |",
        "|---|---|---|---|---|",
        "| room | 5 | 96.10 ± 0.50 [95.48, 96.72] | 0 | higher |",
        "| office | 1 | 82.72 | 3 | inconclusive |",
        "| all | 4 | 94.73 ± 1.80 [91.86, 97.59] | 0 | |",
    ])
    marked, n = results_page.mark_thin_rows(table)
    rows = marked.splitlines()
    assert n == 2 and rows[2] == table.splitlines()[2]  # five runs: as it was
    assert rows[3] == "| office | 1 | - (82.72) | 3 | inconclusive |"  # a count and a word stay
    assert rows[4].startswith("| all | 4 | - (94.73 ± 1.80 [91.86, 97.59]) | 0 |")
    assert results_page.mark_thin_rows("| module | ms |\n|---|---|\n| a | 1.0 |") == ("| module | ms |\n|---|---|\n| a | 1.0 |", 0)


@pytest.mark.slow
def test_the_committed_page_is_what_make_results_writes():
    assert results_page.main(["--check"]) == 0, "docs/RESULTS.md is stale: run make results"
