"""Seeds of one setting, read from their eval.json files: each reading's mean, std and 95 % interval,
and how many runs hold a bar.

    python experiments/seed_table.py [--bar 95 --acc-bar 2.5] [--out DIR --name NAME] \
        LABEL=RUN_A/eval.json,RUN_B/eval.json [LABEL2=...]

With two or more settings, each setting after the first is also compared with the first on the two
Comp ratio readings: the difference of the means and the call ("higher" / "lower" only where the 95 %
intervals separate, else "inconclusive"; ``common.compare``), e.g. a change against the code it
replaces, where seeds pair nothing (other code, other trajectories).

Readings: the paper's point-to-point metrics at the eval's sample count (``completion_ratio``,
``accuracy_cm``) and the exact point-to-mesh ones (``point_to_mesh``), so a scene whose size puts the
point-to-point sampling floor near the bar (``sampling_ceiling_ratio``: a perfect map's ratio) can be
read without it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from common import compare, markdown_table, summarise, write_table

from narutojax.eval.report import lookup

READINGS = (
    ("p2p ratio (%)", ("completion_ratio",)),
    ("p2p Acc (cm)", ("accuracy_cm",)),
    ("p2m ratio (%)", ("point_to_mesh", "completion_ratio")),
    ("p2m Acc (cm)", ("point_to_mesh", "accuracy_cm")),
    ("a perfect map's p2p ratio (%)", ("sampling_ceiling_ratio",)),
)
BARS = ((READINGS[0][1], READINGS[1][1]), (READINGS[2][1], READINGS[3][1]))  # (ratio, Acc) paths: p2p, p2m
RATIOS = (READINGS[0][1], READINGS[2][1])  # the readings compared against the first setting


def reading(metrics: dict, path: tuple[str, ...]):
    """metrics[path[0]][path[1]]... as a float, or None where the eval did not record it."""
    value = lookup(metrics, path)
    return None if value is None else float(value)


def load_groups(specs: list[str]) -> dict[str, list[dict]]:
    """LABEL=FILE,FILE,... -> {label: [eval metrics dicts]} (a clear error for a bad spec or file)."""
    groups = {}
    for spec in specs:
        label, sep, files = spec.partition("=")
        if not sep or not label or not files:
            raise SystemExit(f"seed_table: expected LABEL=EVAL.json[,EVAL.json...], got {spec!r}")
        runs = []
        for name in files.split(","):
            path = Path(name)
            if not path.is_file():
                raise SystemExit(f"seed_table: {path}: no such eval file (narutojax eval RUN writes RUN/eval.json)")
            runs.append(json.loads(path.read_text()))
        groups[label] = runs
    return groups


def table_rows(groups: dict[str, list[dict]], bar: float, acc_bar: float) -> list[list]:
    """One row per group: label, n, each reading's Summary cell, and 'k of n' runs holding the bars
    (ratio >= bar and Acc <= acc_bar) by point to point and by point to mesh."""
    rows, first = [], None
    for label, runs in groups.items():
        summaries = {path: summarise(reading(m, path) for m in runs) for _, path in READINGS}
        cells = [summaries[path].cell() for _, path in READINGS]
        held = []
        for ratio_path, acc_path in BARS:
            ok = [(reading(m, ratio_path) or 0.0) >= bar and (reading(m, acc_path) or float("inf")) <= acc_bar for m in runs]
            held.append(f"{sum(ok)} of {len(runs)}")
        ratios = [summaries[path] for path in RATIOS]
        if first is None:
            first, against = ratios, ["(first)"] * len(RATIOS) if len(groups) > 1 else []
        else:
            against = ["n/a" if s.n == 0 or f.n == 0 else f"{s.mean - f.mean:+.2f}, {compare(s, f)}" for s, f in zip(ratios, first)]
        rows.append([label, len(runs), *cells, *held, *against])
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="+", help="LABEL=EVAL.json,EVAL.json,...")
    ap.add_argument("--bar", type=float, default=95.0, help="completion ratio bar (%%)")
    ap.add_argument("--acc-bar", type=float, default=2.5, help="accuracy bar (cm)")
    ap.add_argument("--out", type=Path, default=None, help="also write NAME.md / NAME.csv here")
    ap.add_argument("--name", default="seeds")
    args = ap.parse_args()
    header = ["setting", "n", *(name for name, _ in READINGS), f"runs >= {args.bar:g} % and Acc <= {args.acc_bar:g} cm, p2p", "p2m"]
    groups = load_groups(args.groups)
    if len(groups) > 1:
        header += [f"p2p ratio vs {next(iter(groups))}", "p2m ratio vs it"]
    rows = table_rows(groups, args.bar, args.acc_bar)
    if args.out is not None:  # writes and prints the table
        write_table(args.out, args.name, header, rows, notes="mean ± std [95 % t interval] over the runs of each setting")
        return
    print(markdown_table(header, rows))


if __name__ == "__main__":
    main()
