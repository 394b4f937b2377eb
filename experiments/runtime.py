"""The runtime breakdown: median ms per module (simulator, mapping, planning, goal search, RRT,
collision checks) and per step, from the runs' timing.json, beside the paper's V100 figures.

    python experiments/runtime.py --scenes procedural:office --steps 300
"""

from __future__ import annotations

import json
from pathlib import Path

from common import mean_std, parser, run_sweep, write_table

PAPER_MS = {
    "sim_ms_per_frame": 24.4,
    "mapping_update_ms": 300.0,
    "planning_step_ms": 2.1,
    "goal_search_ms": 6.8,
    "rrt_ms": 5.77,  # the paper's E-RRT time a plan; timing.json's rrt_ms is the path planner alone on the final map
}


def main() -> None:
    args = parser("runtime", "procedural:office", 300).parse_args()
    results = run_sweep(args, ["full"])
    timings = [json.loads((Path(r["job"]["out"]) / "timing.json").read_text()) for r in results if (Path(r["job"]["out"]) / "timing.json").is_file()]
    keys = sorted({k for t in timings for k in t})
    rows = [[k, mean_std(t.get(k) for t in timings)[0], PAPER_MS.get(k, "")] for k in keys]
    write_table(Path(args.out), "runtime", ["module", "ours (ms or s, see name)", "paper V100 (ms)"], rows, "Ours: the 2-core CPU machine; the paper: one V100 GPU at 680 x 1200.")


if __name__ == "__main__":
    main()
