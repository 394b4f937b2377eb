"""The trajectory-length table: passive orbit scan vs NARUTO with the same number of steps.

    python experiments/trajectory_length.py --scenes procedural:room,procedural:office --steps 300
"""

from __future__ import annotations

from pathlib import Path

from common import mean_std, parser, run_sweep, write_table


def main() -> None:
    args = parser("trajectory_length", "procedural:room,procedural:office", 300).parse_args()
    results = run_sweep(args, ["passive", "full"])
    rows = []
    for scene in [s for s in args.scenes.split(",") if s]:
        for variant, label in (("passive", "passive orbit"), ("full", "NARUTO")):
            runs = [r["metrics"] for r in results if r["job"]["scene"] == scene and r["job"]["variant"] == variant]
            rows.append([scene, label, mean_std(m.get("trajectory_length_m") for m in runs)[0], mean_std(m.get("completion_ratio") for m in runs)[0], len(runs)])
    write_table(Path(args.out), "trajectory_length", ["scene", "method", "path (m)", "Comp ratio (%)", "runs"], rows)


if __name__ == "__main__":
    main()
