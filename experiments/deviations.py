"""The measured effect of each deviation from the paper / reference code (docs/DEVIATIONS.md).

Each row runs NARUTO with one switch set back to the paper's (or the reference code's) value;
the first row is ours as shipped. Mean, std and 95 % interval over seeds of Comp ratio, Acc,
Comp, and the paired per-seed difference of Comp ratio against ours.

    python experiments/deviations.py --trials 3 --steps 300            # procedural:room, demo preset
    python experiments/deviations.py --rows ours,eq8-sigma-only --trials 3
"""

from __future__ import annotations

from pathlib import Path

from common import chosen_rows, code_match, metric_cells, paired, paired_call, parser, row_results, write_table

from narutojax import sweep

# (name, what is set back, overrides); order = priority when a sweep runs across sessions
ROWS = [
    ("ours", "as shipped", []),
    ("eq8-sigma-only", "Eq. 8 trains only sigma^2 (stop-gradient on d_hat and the weights)", ["mapping.kendall_geometry=false"]),
    ("paper-planner-fallback", "no escape move, bans for good, Stay when no goal scores", ["planning.escape=false", "planning.ban_map_updates=0", "planning.no_goal_look_around=false"]),
    ("paper-collision", "collision where SDF <= 5 cm (no 3 cm margin)", ["planning.collision_margin=0.0"]),
    ("reference-uncertainty-lr", "uncertainty Adam lr 1 (reference)", ["mapping.uncertainty_lr=1.0"]),
    ("paper-reachability", "reachability by a full-volume RRT", ["planning.reachability=rrt"]),
    ("coslam-rgb-no-depth", "colour weight 0.0025 on rays without depth (Co-SLAM's effective)", ["mapping.w_rgb_no_depth=0.0025"]),
    ("eq8-replaces-depth", "no plain depth loss beside Eq. 8", ["mapping.w_depth=0.0"]),
    ("reference-target-ties", "never-observed ties by index (reference)", ["planning.target_ties=index"]),
    ("coslam-band", "band samples evenly spaced from D - tr to D + tr, not jittered (Co-SLAM)", ["mapping.jitter_band=false"]),
    ("paper-misses", "a ray without a return is no evidence (measurable only where rays escape)", ["mapping.miss_free_space=false"]),
]


def main() -> None:
    p = parser("deviations", "procedural:room", 300, 3)
    p.add_argument("--rows", default=",".join(r[0] for r in ROWS), help="comma list of row names")
    args = p.parse_args()
    chosen = chosen_rows(ROWS, args.rows)
    scenes = [s for s in args.scenes.split(",") if s]
    by_row = {}
    for name, _, overrides in chosen:
        jobs = sweep.make_jobs(scenes, args.trials, ["full"], args.steps, Path(args.out) / "jobs" / name, args.preset, [*args.overrides, *overrides])
        by_row[name] = {(r["job"]["scene"], r["job"]["trial"]): r["metrics"] for r in row_results(args, name, jobs)}
    ours = by_row.get("ours", {})
    header = ["row", "set back", "runs", "Comp ratio (%)", "Acc (cm)", "Comp (cm)", "GT collisions", "ratio - ours (paired)", "call", "code vs ours"]
    rows = []
    for name, what, _ in chosen:
        runs = by_row[name]
        keys = sorted(runs)
        diff = paired([runs[k].get("completion_ratio") for k in keys if k in ours], [ours[k].get("completion_ratio") for k in keys if k in ours])
        call = "" if name == "ours" else {"higher": "better than ours", "lower": "worse than ours", "inconclusive": "inconclusive"}[paired_call(diff)]
        collisions = sum(int(runs[k].get("gt_collisions", 0)) for k in keys)
        pairs = [k for k in keys if k in ours]
        code = "" if name == "ours" or not pairs else code_match([runs[k] for k in pairs], [ours[k] for k in pairs])
        rows.append([name, what, len(keys), *metric_cells([runs[k] for k in keys]), collisions, "" if name == "ours" or diff.n == 0 else diff.cell(), call, code])
    notes = (
        f"Scenes: {args.scenes}; {args.trials} seed(s) per row; {args.steps} steps; preset {args.preset}. "
        "Cells: mean ± sample std [95 % t interval of the mean]. 'call' reads the paired per-seed difference "
        "of Comp ratio against ours: a difference is called only where its 95 % interval excludes 0. "
        "'code vs ours': whether each pair ran the same sources (metrics.json code_fingerprint); a pair across "
        "other code measures more than the row's switch, and 'unrecorded' runs predate the fingerprint."
    )
    write_table(Path(args.out), "deviations", header, rows, notes)


if __name__ == "__main__":
    main()
