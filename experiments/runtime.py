"""The runtime breakdown: ms per module (simulator, mapping, planning, goal search, RRT, collision
checks) and per step, from the runs' timing.json (each a median within its run), as mean ± std [95 % t
interval] over the runs (5 trials by default), beside the paper's V100 figures.

    python experiments/runtime.py --scenes procedural:office --steps 300
"""

from __future__ import annotations

import json
from pathlib import Path

from common import parser, run_sweep, summarise, write_table

PAPER_MS = {
    "sim_ms_per_frame": 24.4,
    "mapping_update_ms": 300.0,
    "planning_step_ms": 2.1,
    "goal_search_ms": 6.8,
    "rrt_ms": 5.77,  # the paper's E-RRT time a plan; timing.json's rrt_ms is the path planner alone on the final map
}
HEADER = ["module", "runs", "ours (ms or s, see name)", "paper V100 (ms)"]


def report_rows(timings: list[dict]) -> list[list]:
    """One row per timing.json key over the runs' timing dicts. -> rows of ``HEADER``."""
    keys = sorted({k for t in timings for k in t if isinstance(t[k], (int, float))})
    rows = []
    for key in keys:
        summary = summarise(t.get(key) for t in timings)
        rows.append([key, summary.n, summary.cell(), PAPER_MS.get(key, "")])
    return rows


def main() -> None:
    args = parser("runtime", "procedural:office", 300).parse_args()
    results = run_sweep(args, ["full"])
    timings = [json.loads((Path(r["job"]["out"]) / "timing.json").read_text()) for r in results if (Path(r["job"]["out"]) / "timing.json").is_file()]
    notes = "Cells: mean ± sample std [95 % t interval of the mean] over the runs. Ours: the 2-core CPU machine; the paper: one V100 GPU at 680 x 1200."
    write_table(Path(args.out), "runtime", HEADER, report_rows(timings), notes)


if __name__ == "__main__":
    main()
