"""Completion against steps: the paper's planner, the efficient planner, the passive orbit and the
lawn-mower scan, mean and 95 % band over seeds (the exploration issue's curve).

Every run takes a completion snapshot every ``--every`` steps (``loop.snapshot_every``); the table
gives, per snapshot step and method, mean ± std [95 % interval] of the completion ratio, and the
paired per-seed difference of the area under the curve (efficient minus paper).

    python experiments/efficiency.py --scenes procedural:room,procedural:office --trials 5 --steps 400
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from common import paired, parser, run_jobs, summarise, write_table

from narutojax import sweep

METHODS = [  # (name, sweep variant, overrides)
    ("paper", "full", ["planning.variant=paper"]),
    ("efficient", "full", ["planning.variant=efficient"]),
    ("orbit", "passive", []),
    ("lawnmower", "passive-lawnmower", []),
]


def area_under_curve(steps, ratio) -> float:
    """Mean completion (%) over the snapshot steps (trapezoid over the steps, divided by their span)."""
    steps, ratio = np.asarray(steps, np.float64), np.asarray(ratio, np.float64)
    if len(steps) < 2:
        return float(ratio[0]) if len(ratio) else float("nan")
    return float(np.trapezoid(ratio, steps) / (steps[-1] - steps[0]))


def auc_of(runs: dict, name: str, scene: str, trial: int):
    """The area under one run's completion curve, or None when it has none."""
    c = runs[name].get((scene, trial), {})
    return area_under_curve(c["steps"], c["ratio"]) if c.get("steps") else None


def plot(path: Path, curves: dict, title: str) -> None:
    """Mean completion with its 95 % band per method. curves: name -> (steps (K,), runs (R, K))."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4.2))
    ax = fig.subplots()
    for name, (steps, runs) in curves.items():
        stats = [summarise(runs[:, k]) for k in range(runs.shape[1])]
        mean = np.array([s.mean for s in stats])
        ax.plot(steps, mean, "o-", label=f"{name} (n={runs.shape[0]})")
        if runs.shape[0] > 1:
            ax.fill_between(steps, [s.lo for s in stats], [s.hi for s in stats], alpha=0.2)
    ax.set_xlabel("step")
    ax.set_ylabel("completion ratio @5 cm (%)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.savefig(path, dpi=110, bbox_inches="tight")


def main() -> None:
    p = parser("efficiency", "procedural:room,procedural:office", 400, 5)
    p.add_argument("--every", type=int, default=50, help="snapshot every this many steps")
    p.add_argument("--methods", default=",".join(m[0] for m in METHODS), help="comma list of methods")
    args = p.parse_args()
    chosen = [m for m in METHODS if m[0] in args.methods.split(",")]
    scenes = [s for s in args.scenes.split(",") if s]
    runs = {}
    for name, variant, overrides in chosen:
        jobs = sweep.make_jobs(scenes, args.trials, [variant], args.steps, Path(args.out) / "jobs" / name, args.preset, [*args.overrides, *overrides, f"loop.snapshot_every={args.every}"])
        results = [r for r in (sweep.finished(j) for j in jobs) if r is not None] if args.report_only else run_jobs(args, jobs)
        for res in results:
            if res["status"] == "failed":
                print(f"job failed: {name} {res['job']['scene']} trial {res['job']['trial']}: {res['error']}", file=sys.stderr)
        runs[name] = {(r["job"]["scene"], r["job"]["trial"]): r["metrics"].get("completion_curve") or {} for r in results if r["status"] != "failed"}
    header = ["scene", "method", "runs", *[f"step {s}" for s in range(args.every, args.steps + 1, args.every)], "AUC (%)"]
    rows = []
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for scene in scenes:
        curves = {}
        for name, _, _ in chosen:
            got = [c for (sc, _), c in sorted(runs[name].items()) if sc == scene and c.get("steps")]
            if not got:
                continue
            steps = np.asarray(got[0]["steps"])
            table = np.array([c["ratio"] for c in got if list(c["steps"]) == list(steps)])
            curves[name] = (steps, table)
            cells = [summarise(table[:, k]).cell(1) for k in range(table.shape[1])]
            auc = summarise([area_under_curve(steps, r) for r in table]).cell(1)
            rows.append([scene, name, len(table), *cells, auc])
        if "paper" in runs and "efficient" in runs:
            trials = range(args.trials)
            diff = paired([auc_of(runs, "efficient", scene, t) for t in trials], [auc_of(runs, "paper", scene, t) for t in trials])
            rows.append([scene, "efficient - paper (paired AUC)", diff.n, *[""] * (len(header) - 4), diff.cell(2)])
        if curves:
            plot(out / f"efficiency_{scene.replace(':', '_')}.png", curves, f"{scene}, {args.preset} preset")
    notes = (
        f"Scenes: {args.scenes}; {args.trials} seed(s); {args.steps} steps, a snapshot every {args.every}; preset {args.preset}. "
        "Cells: completion ratio (%, uncropped procedural GT) mean ± sample std [95 % t interval]. AUC: mean completion over the snapshot steps. "
        "A difference is called only where its paired 95 % interval excludes 0."
    )
    write_table(out, "efficiency", header, rows, notes)


if __name__ == "__main__":
    main()
