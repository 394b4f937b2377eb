"""The Neural SLAM rows (issue 16; the paper's Table 2 "Neural SLAM" block): Co-SLAM with tracking on
the passive orbit (with and without ActiveRay), and NARUTO with tracking under actuation and depth
noise, beside dead reckoning (no tracking: the agent believes its commanded poses) under the same
noise. Mean, std and 95 % interval over seeds of Comp ratio, Acc, Comp and the ATE RMSE (no
alignment: the first pose is known), and the GT collisions.

    python experiments/slam.py --trials 1 --steps 300                       # procedural:room, demo preset
    python experiments/slam.py --rows naruto-track,naruto-track-5mm,dead-reckoning-5mm --trials 3
"""

from __future__ import annotations

from pathlib import Path

from common import chosen_rows, metric_cells, parser, row_results, summarise, write_table

from narutojax import sweep

TRACK = ["tracking.enabled=true"]
NOISE_5MM = ["noise.translation_std=0.005", "noise.rotation_std_deg=0.5", "noise.depth_std=0.005"]
NOISE_1CM = ["noise.translation_std=0.01", "noise.rotation_std_deg=1.0", "noise.depth_std=0.005"]

# (name, what, variant, overrides); order = priority when a sweep runs across sessions
ROWS = [
    ("coslam-track", "Co-SLAM, tracking, passive orbit", "passive", TRACK),
    ("coslam-actray-track", "Co-SLAM w/ ActRay, tracking, passive orbit", "passive-active-rays", TRACK),
    ("naruto-track", "NARUTO, tracking, no noise", "full", TRACK),
    ("naruto-track-5mm", "NARUTO, tracking, moves 5 mm / 0.5 deg, depth 5 mm", "full", [*TRACK, *NOISE_5MM]),
    ("dead-reckoning-5mm", "NARUTO, no tracking, moves 5 mm / 0.5 deg, depth 5 mm", "full", NOISE_5MM),
    ("naruto-track-1cm", "NARUTO, tracking, moves 1 cm / 1 deg, depth 5 mm", "full", [*TRACK, *NOISE_1CM]),
    ("dead-reckoning-1cm", "NARUTO, no tracking, moves 1 cm / 1 deg, depth 5 mm", "full", NOISE_1CM),
    ("naruto-track-5mm-depth0", "NARUTO, tracking, moves 5 mm / 0.5 deg, exact depth", "full", [*TRACK, *NOISE_5MM[:2]]),
]


def main() -> None:
    p = parser("slam", "procedural:room", 300)
    p.add_argument("--rows", default=",".join(r[0] for r in ROWS), help="comma list of row names")
    args = p.parse_args()
    chosen = chosen_rows(ROWS, args.rows)
    scenes = [s for s in args.scenes.split(",") if s]
    by_row = {}
    for name, _, variant, overrides in chosen:
        jobs = sweep.make_jobs(scenes, args.trials, [variant], args.steps, Path(args.out) / "jobs" / name, args.preset, [*args.overrides, *overrides])
        by_row[name] = row_results(args, name, jobs)
    header = ["scene", "row", "what", "runs", "Comp ratio (%)", "Acc (cm)", "Comp (cm)", "ATE RMSE (cm)", "GT collisions"]
    rows = []
    for scene in scenes:
        for name, what, _, _ in chosen:
            runs = [r["metrics"] for r in by_row[name] if r["job"]["scene"] == scene]
            if not runs:
                continue
            collisions = sum(int(m.get("gt_collisions", 0)) for m in runs)
            ate = summarise(m.get("ate_rmse_cm") for m in runs).cell()
            rows.append([scene, name, what, len(runs), *metric_cells(runs), ate, collisions])
    notes = (
        f"Scenes: {args.scenes}; {args.trials} seed(s) per row; {args.steps} steps; preset {args.preset}. "
        "Cells: mean ± sample std [95 % t interval of the mean]. Noise per executed move: a Gaussian of that std on each "
        "translation axis and each axis-angle component; depth noise on every return. ATE: no alignment (the first pose is known)."
    )
    write_table(Path(args.out), "slam", header, rows, notes)


if __name__ == "__main__":
    main()
