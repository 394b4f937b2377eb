"""Which planner `make demo` flies (issue 37): the paper's planner against ours (``planning.variant``),
demo preset, ``procedural:room``, 300 steps, the same seeds for both. Per row: Comp ratio, Acc, Comp
(mean ± std [95 % t interval]), GT collisions and outside poses summed; then the paired difference
ours - paper per seed with its interval and call, and whether the pairs ran the same code.

    python experiments/demo_planners.py                 # 5 seeds each (about 35 minutes on 2 cores)
    python experiments/demo_planners.py --report-only   # the table from the committed jobs
"""

from __future__ import annotations

from pathlib import Path

from common import chosen_rows, code_match, metric_cells, paired, paired_call, parser, row_results, write_table

from narutojax import sweep

# (name, what, overrides): the rows; the paired difference is "efficient" - "paper"
ROWS = [
    ("paper", "the paper's planner (planning.variant=paper)", ["planning.variant=paper"]),
    ("efficient", "ours (planning.variant=efficient)", ["planning.variant=efficient"]),
]


def row_jobs(args, name: str, overrides: list[str]) -> list[dict]:
    """The jobs of one row: seeds 0 .. trials - 1 of each scene, under ``<out>/jobs/<name>``."""
    scenes = [s for s in args.scenes.split(",") if s]
    return sweep.make_jobs(scenes, args.trials, ["full"], args.steps, Path(args.out) / "jobs" / name, args.preset, [*args.overrides, *overrides])


def report(by_row: dict[str, list[dict]], scenes: list[str]) -> list[list]:
    """Rows of the table: one per planner and scene, then the paired difference per scene."""
    rows = []
    for scene in scenes:
        runs = {name: {r["job"]["trial"]: r["metrics"] for r in by_row.get(name, []) if r["job"]["scene"] == scene} for name, _, _ in ROWS}
        for name, what, _ in ROWS:
            m = list(runs[name].values())
            if not m:
                continue
            hits = sum(int(x.get("gt_collisions", 0)) for x in m), sum(int(x.get("outside_poses", 0)) for x in m)
            rows.append([scene, what, len(m), *metric_cells(m), *hits, ""])
        seeds = sorted(set(runs["paper"]) & set(runs["efficient"]))
        if seeds:
            ours, theirs = [runs["efficient"][s] for s in seeds], [runs["paper"][s] for s in seeds]
            diff = paired([m["completion_ratio"] for m in ours], [m["completion_ratio"] for m in theirs])
            rows.append([scene, f"ours - paper, paired over seeds {seeds[0]}-{seeds[-1]}", len(seeds), diff.cell(), "", "", "", "", f"{paired_call(diff)}; code {code_match(ours, theirs)}"])
    return rows


def main(argv=None) -> None:
    p = parser("demo_planners", "procedural:room", 300, 5)
    p.add_argument("--rows", default=",".join(r[0] for r in ROWS), help="comma list of row names")
    args = p.parse_args(argv)
    by_row = {name: row_results(args, name, row_jobs(args, name, overrides)) for name, _, overrides in chosen_rows(ROWS, args.rows)}
    header = ["scene", "planner", "runs", "Comp ratio (%)", "Acc (cm)", "Comp (cm)", "GT collisions", "outside poses", "call"]
    notes = (
        f"Scenes: {args.scenes}; {args.trials} seed(s) per planner; {args.steps} steps; preset {args.preset}. "
        "Cells: mean ± sample std [95 % t interval of the mean]; the paired row: the per-seed difference of Comp ratio "
        "(points), 'higher' / 'lower' only where its interval excludes 0."
    )
    write_table(Path(args.out), "demo_planners", header, report(by_row, [s for s in args.scenes.split(",") if s]), notes)


if __name__ == "__main__":
    main()
