"""The paper's ablation table: Full, w/o ActiveRay, Uncertainty Net, passive mapping with and
without active rays; per scene and over all scenes: Comp ratio, Acc and Comp as mean ± std [95 %
t interval of the mean] over trials, and each variant's paired per-trial difference of Comp ratio
against Full (same scene and seed), called only where its interval excludes 0.

    python experiments/ablation.py --scenes procedural:room,procedural:office --trials 5 --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import code_match, metric_cells, paired_call, paired_with, parser, run_sweep, write_table

ROWS = [
    ("full", "NARUTO (full)", (1.61, 1.66, 97.20)),
    ("no-active-rays", "w/o ActiveRay", (1.67, 1.76, 96.89)),
    ("uncertainty-net", "Uncertainty Net", (1.69, 2.05, 94.62)),
    ("passive", "passive mapping", (1.96, 2.00, 93.79)),
    ("passive-active-rays", "passive mapping + ActiveRay", (1.96, 1.98, 93.90)),
]


def main() -> None:
    args = parser("ablation", "procedural:room,procedural:office", 300, 5).parse_args()
    results = run_sweep(args, [v for v, _, _ in ROWS])
    header = ["scene", "variant", "runs", "Comp ratio (%)", "Acc (cm)", "Comp (cm)", "ratio - Full (paired)", "call", "code vs Full", "paper Acc / Comp / ratio (Replica)"]
    scenes = sorted({r["job"]["scene"] for r in results})
    by_key = {(r["job"]["scene"], r["job"]["variant"], r["job"]["trial"]): r["metrics"] for r in results}
    rows = []
    for scene in ["all scenes", *scenes] if len(scenes) > 1 else scenes:
        for variant, label, paper in ROWS:
            keys = sorted(k for k in by_key if k[1] == variant and scene in ("all scenes", k[0]))
            diff, pairs = paired_with(by_key, keys, "full")
            code = code_match([by_key[k] for k in pairs], [by_key[(k[0], "full", k[2])] for k in pairs]) if pairs else ""
            versus = ("", "", "") if variant == "full" or diff.n == 0 else (diff.cell(), paired_call(diff), code)
            rows.append([scene, label, len(keys), *metric_cells([by_key[k] for k in keys]), *versus, " / ".join(f"{p:.2f}" for p in paper)])
    notes = (
        f"Scenes: {args.scenes}; {args.trials} trial(s) each; {args.steps} steps; preset {args.preset}. "
        "Cells: mean ± sample std [95 % t interval of the mean]; 'call' reads the paired per-trial difference of Comp ratio "
        "against Full: higher / lower only where its 95 % interval excludes 0. "
        "GT: the procedural scene meshes, uncropped (they hold no unobservable faces); reconstructions culled by the run's cameras. "
        "Paper figures: Replica, 8 scenes, 2000 steps, 5 trials (other scenes, another camera)."
    )
    write_table(Path(args.out), "ablation", header, rows, notes)


if __name__ == "__main__":
    main()
