"""The paper's Grid-vs-Net figure: log uncertainty sum and completion ratio over steps for the
uncertainty grid (NARUTO) and the uncertainty net ablation; the table has one row per run and, per
scene and variant, mean ± std [95 % t interval] over the trials (5 by default), with Net's paired
per-trial difference of Comp ratio against Grid (called only where its interval excludes 0).

    python experiments/grid_vs_net.py --scenes procedural:room --steps 300 --set loop.snapshot_every=50
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from common import paired_call, paired_with, parser, run_sweep, summarise, write_table

HEADER = ["run", "runs", "final log uncertainty sum", "final Comp ratio (%)", "Acc (cm)", "ratio - Grid (paired)", "call"]
VARIANTS = (("full", "Grid"), ("uncertainty-net", "Net"))


def report_rows(runs: list[dict]) -> list[list]:
    """Rows of ``HEADER``: one per run, then one summary per scene and variant. runs: dicts with
    scene, variant, trial, log_unc (the final log uncertainty sum), ratio, acc."""
    rows = [[f"{dict(VARIANTS)[r['variant']]} {r['scene']} t{r['trial']}", 1, r["log_unc"], r["ratio"], r["acc"], "", ""] for r in runs]
    by_key = {(r["scene"], r["variant"], r["trial"]): r for r in runs}
    for scene in sorted({r["scene"] for r in runs}):
        for variant, label in VARIANTS:
            keys = sorted(k for k in by_key if k[:2] == (scene, variant))
            if not keys:
                continue
            cells = [summarise(by_key[k][field] for k in keys).cell() for field in ("log_unc", "ratio", "acc")]
            versus = ["", ""]
            if variant != "full":
                diff, _ = paired_with(by_key, keys, "full", "ratio")
                versus = [diff.cell(), paired_call(diff)] if diff.n else ["n/a", ""]
            rows.append([f"{label} {scene}, all trials", len(keys), *cells, *versus])
    return rows


def main() -> None:
    p = parser("grid_vs_net", "procedural:room", 300)
    args = p.parse_args()
    if not any(o.startswith("loop.snapshot_every") for o in args.overrides):
        args.overrides.append(f"loop.snapshot_every={max(args.steps // 6, 1)}")
    results = run_sweep(args, ["full", "uncertainty-net"])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    runs = []
    for res in results:
        variant = "Grid" if res["job"]["variant"] == "full" else "Net"
        folder = Path(res["job"]["out"])
        label = f"{variant} {res['job']['scene']} t{res['job']['trial']}"
        with np.load(folder / "records.npz") as rec:
            unc = rec["uncertainty_sum"]
        axes[0].plot(np.arange(1, len(unc) + 1), np.log(np.maximum(unc, 1e-12)), label=label)
        curve = res["metrics"].get("completion_curve") or {"steps": [], "ratio": []}
        axes[1].plot(curve["steps"], curve["ratio"], "o-", label=label)
        job = res["job"]
        runs.append({"scene": job["scene"], "variant": job["variant"], "trial": job["trial"], "log_unc": float(np.log(max(unc[-1], 1e-12))), "ratio": res["metrics"].get("completion_ratio"), "acc": res["metrics"].get("accuracy_cm")})
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("log uncertainty sum")
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("completion ratio @5 cm (%) (snapshots, 5 cm mesh)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out / "grid_vs_net.png", dpi=100)
    notes = f"{args.trials} trial(s) per scene and variant; {args.steps} steps; preset {args.preset}. Summary cells: mean ± sample std [95 % t interval of the mean]."
    write_table(out, "grid_vs_net", HEADER, report_rows(runs), notes)


if __name__ == "__main__":
    main()
