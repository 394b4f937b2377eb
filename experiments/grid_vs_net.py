"""The paper's Grid-vs-Net figure: log uncertainty sum and completion ratio over steps for the
uncertainty grid (NARUTO) and the uncertainty net ablation.

    python experiments/grid_vs_net.py --scenes procedural:room --steps 300 --set loop.snapshot_every=50
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from common import parser, run_sweep, write_table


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
    rows = []
    for res in results:
        variant = "Grid" if res["job"]["variant"] == "full" else "Net"
        folder = Path(res["job"]["out"])
        label = f"{variant} {res['job']['scene']} t{res['job']['trial']}"
        with np.load(folder / "records.npz") as rec:
            unc = rec["uncertainty_sum"]
        axes[0].plot(np.arange(1, len(unc) + 1), np.log(np.maximum(unc, 1e-12)), label=label)
        curve = res["metrics"].get("completion_curve") or {"steps": [], "ratio": []}
        axes[1].plot(curve["steps"], curve["ratio"], "o-", label=label)
        rows.append([label, float(np.log(max(unc[-1], 1e-12))), res["metrics"].get("completion_ratio"), res["metrics"].get("accuracy_cm")])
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
    write_table(out, "grid_vs_net", ["run", "final log uncertainty sum", "final Comp ratio (%)", "Acc (cm)"], rows)


if __name__ == "__main__":
    main()
