"""The paper's main results table: Acc / Comp / Comp ratio / MAD per scene and over all scenes, each
as mean ± std [95 % t interval of the mean] over trials (``common.summarise``; 5 trials by default).

    python experiments/results_table.py --scenes replica:office0,replica:room0 --preset replica --steps 2000
    python experiments/results_table.py --scenes procedural:room,procedural:office,procedural:apartment --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import metric_cells, parser, run_sweep, summarise, write_table

HEADER = ["scene", "runs", "Acc (cm)", "Comp (cm)", "Comp ratio (%)", "MAD (cm)", "ref. Acc", "ref. Comp", "ref. Comp ratio"]


def report_rows(results: list[dict], scenes: list[str]) -> list[list]:
    """One row per scene and one over all of them (finished sweep results: dicts with "job" and
    "metrics"): the run count, then one ``Summary.cell`` per metric. -> rows of ``HEADER``."""
    rows, all_runs = [], []
    for scene in scenes:
        runs = [r["metrics"] for r in results if r["job"]["scene"] == scene]
        all_runs += runs
        rows.append(_row(scene, runs))
    rows.append(_row("all scenes", all_runs))
    return rows


def _row(name: str, runs: list[dict]) -> list:
    swapped = [r.get("reference_swapped") or {} for r in runs]
    ref = [summarise(s.get(k) for s in swapped).cell() for k in ("acc_cm", "comp_cm", "comp_ratio")]
    return [name, len(runs), *metric_cells(runs, ("accuracy_cm", "completion_cm", "completion_ratio", "mad_cm")), *ref]


def main() -> None:
    args = parser("results_table", "procedural:room,procedural:office", 300).parse_args()
    results = run_sweep(args, ["full"])
    rows = report_rows(results, [s for s in args.scenes.split(",") if s])
    notes = (
        f"Scenes: {args.scenes}; {args.trials} trial(s) each; {args.steps} steps; preset {args.preset}. "
        "Cells: mean ± sample std [95 % t interval of the mean]. "
        "Correct metrics first (Acc = recon -> GT, Comp = GT -> recon, ratio = % GT points within 5 cm); "
        "'ref.' columns are the reference evaluation's swapped figures, comparable with published tables. "
        "Paper (Replica mean): Acc 1.61, Comp 1.66, Comp ratio 97.20; MP3D: MAD 1.44, Acc 6.31, Comp 3.00, ratio 90.18."
    )
    write_table(Path(args.out), "results", HEADER, rows, notes)


if __name__ == "__main__":
    main()
