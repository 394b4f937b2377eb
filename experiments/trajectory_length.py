"""The trajectory-length table: passive orbit scan vs NARUTO with the same number of steps; path length
and Comp ratio as mean ± std [95 % t interval] over trials (5 by default), and NARUTO's paired
per-trial difference of Comp ratio against the orbit, called only where its interval excludes 0.

    python experiments/trajectory_length.py --scenes procedural:room,procedural:office --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import metric_cells, paired_call, paired_with, parser, run_sweep, write_table

METHODS = (("passive", "passive orbit"), ("full", "NARUTO"))
HEADER = ["scene", "method", "runs", "path (m)", "Comp ratio (%)", "ratio - orbit (paired)", "call"]


def report_rows(results: list[dict], scenes: list[str]) -> list[list]:
    """Rows of ``HEADER``, two per scene (finished sweep results: dicts with "job" and "metrics")."""
    by_key = {(r["job"]["scene"], r["job"]["variant"], r["job"]["trial"]): r["metrics"] for r in results}
    rows = []
    for scene in scenes:
        for variant, label in METHODS:
            keys = sorted(k for k in by_key if k[:2] == (scene, variant))
            versus = ["", ""]
            if variant != "passive":
                diff, _ = paired_with(by_key, keys, "passive")
                versus = [diff.cell(), paired_call(diff)] if diff.n else ["n/a", ""]
            rows.append([scene, label, len(keys), *metric_cells([by_key[k] for k in keys], ("trajectory_length_m", "completion_ratio")), *versus])
    return rows


def main() -> None:
    args = parser("trajectory_length", "procedural:room,procedural:office", 300).parse_args()
    results = run_sweep(args, ["passive", "full"])
    rows = report_rows(results, [s for s in args.scenes.split(",") if s])
    notes = f"{args.trials} trial(s) per scene and method; {args.steps} steps; preset {args.preset}. Cells: mean ± sample std [95 % t interval of the mean]."
    write_table(Path(args.out), "trajectory_length", HEADER, rows, notes)


if __name__ == "__main__":
    main()
