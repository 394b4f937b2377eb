"""The paper's main results table: Acc / Comp / Comp ratio / MAD per scene, mean over trials.

    python experiments/results_table.py --scenes replica:office0,replica:room0 --preset replica --trials 5 --steps 2000
    python experiments/results_table.py --scenes procedural:room,procedural:office,procedural:apartment --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import mean_std, parser, run_sweep, write_table


def main() -> None:
    args = parser("results_table", "procedural:room,procedural:office", 300).parse_args()
    results = run_sweep(args, ["full"])
    header = ["scene", "Acc (cm)", "Comp (cm)", "Comp ratio (%)", "MAD (cm)", "ref. Acc", "ref. Comp", "ref. Comp ratio", "trials"]
    rows, all_runs = [], []
    for scene in [s for s in args.scenes.split(",") if s]:
        runs = [r["metrics"] for r in results if r["job"]["scene"] == scene]
        all_runs += runs
        rows.append(_row(scene, runs))
    rows.append(_row("mean", all_runs))
    notes = (
        "Correct metrics first (Acc = recon -> GT, Comp = GT -> recon, ratio = % GT points within 5 cm); "
        "'ref.' columns are the reference evaluation's swapped figures, comparable with published tables. "
        "Paper (Replica mean): Acc 1.61, Comp 1.66, Comp ratio 97.20; MP3D: MAD 1.44, Acc 6.31, Comp 3.00, ratio 90.18."
    )
    write_table(Path(args.out), "results", header, rows, notes)


def _row(name, runs):
    def m(key):
        return mean_std(r.get(key) for r in runs)[0]

    def ref(key):
        return mean_std((r.get("reference_swapped") or {}).get(key) for r in runs)[0]

    return [name, m("accuracy_cm"), m("completion_cm"), m("completion_ratio"), m("mad_cm"), ref("acc_cm"), ref("comp_cm"), ref("comp_ratio"), len(runs)]


if __name__ == "__main__":
    main()
