"""The paper's ablation table: Full, w/o ActiveRay, Uncertainty Net, passive mapping with and
without active rays; mean (and std) over trials of Acc / Comp / Comp ratio, over all scenes
and per scene.

    python experiments/ablation.py --scenes procedural:room,procedural:office --trials 2 --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import mean_std, parser, run_sweep, write_table

ROWS = [
    ("full", "NARUTO (full)", (1.61, 1.66, 97.20)),
    ("no-active-rays", "w/o ActiveRay", (1.67, 1.76, 96.89)),
    ("uncertainty-net", "Uncertainty Net", (1.69, 2.05, 94.62)),
    ("passive", "passive mapping", (1.96, 2.00, 93.79)),
    ("passive-active-rays", "passive mapping + ActiveRay", (1.96, 1.98, 93.90)),
]


def main() -> None:
    args = parser("ablation", "procedural:room,procedural:office", 300, 2).parse_args()
    results = run_sweep(args, [v for v, _, _ in ROWS])
    header = ["scene", "variant", "Acc (cm)", "Acc std", "Comp (cm)", "Comp std", "Comp ratio (%)", "ratio std", "runs", "paper Acc / Comp / ratio (Replica)"]
    scenes = sorted({r["job"]["scene"] for r in results})
    rows = []
    for scene in ["all scenes", *scenes] if len(scenes) > 1 else scenes:
        for variant, label, paper in ROWS:
            runs = [r["metrics"] for r in results if r["job"]["variant"] == variant and scene in ("all scenes", r["job"]["scene"])]
            acc, acc_s = mean_std(m.get("accuracy_cm") for m in runs)
            comp, comp_s = mean_std(m.get("completion_cm") for m in runs)
            ratio, ratio_s = mean_std(m.get("completion_ratio") for m in runs)
            rows.append([scene, label, acc, acc_s, comp, comp_s, ratio, ratio_s, len(runs), " / ".join(f"{p:.2f}" for p in paper)])
    notes = (
        f"Scenes: {args.scenes}; {args.trials} trial(s) each; {args.steps} steps; preset {args.preset}. "
        "GT: the procedural scene meshes, uncropped (they hold no unobservable faces); reconstructions culled by the run's cameras. "
        "Paper figures: Replica, 8 scenes, 2000 steps, 5 trials (other scenes, another camera)."
    )
    write_table(Path(args.out), "ablation", header, rows, notes)


if __name__ == "__main__":
    main()
