"""Reports of reconstruction metrics: Markdown tables and JSON files.

The correct metrics (``narutojax.eval.metrics``) come first; the reference evaluation's swapped
figures, which are what published tables print, follow in columns marked "ref." so that a
reader can compare with the paper without mistaking them for ours.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

# (column title, key path in a metrics dict)
COLUMNS = (
    ("Acc (cm)", ("accuracy_cm",)),
    ("Comp (cm)", ("completion_cm",)),
    ("Comp ratio (%)", ("completion_ratio",)),
)
MAD_COLUMN = ("MAD (cm)", ("mad_cm",))
POINT_TO_MESH_COLUMNS = (  # exact distances to the other mesh: no sampling floor (eval.metrics)
    ("p2m Acc (cm)", ("point_to_mesh", "accuracy_cm")),
    ("p2m Comp (cm)", ("point_to_mesh", "completion_cm")),
    ("p2m Comp ratio (%)", ("point_to_mesh", "completion_ratio")),
)
REFERENCE_COLUMNS = (
    ("ref. Acc (cm)", ("reference_swapped", "acc_cm")),
    ("ref. Comp (cm)", ("reference_swapped", "comp_cm")),
    ("ref. Comp ratio (%)", ("reference_swapped", "comp_ratio")),
)


def lookup(metrics: Mapping, path: tuple[str, ...]):
    """The value at a key path of a nested dict, or None when absent."""
    value = metrics
    for key in path:
        if not isinstance(value, Mapping) or key not in value:
            return None
        value = value[key]
    return value


def format_value(value, digits: int = 2) -> str:
    """A number with ``digits`` decimals; 'inf' / 'nan' spelled out; '-' for a missing value."""
    if value is None:
        return "-"
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.{digits}f}"


def table_columns(rows: Iterable[Mapping], reference: bool = True) -> list[tuple[str, tuple[str, ...]]]:
    """The columns for these rows: Acc / Comp / Comp ratio, MAD when any row has it, the
    point-to-mesh figures when any row has them, then the reference's swapped figures when ``reference``."""
    rows = list(rows)
    columns = list(COLUMNS)
    if any(lookup(r, MAD_COLUMN[1]) is not None for r in rows):
        columns.append(MAD_COLUMN)
    if any(lookup(r, ("point_to_mesh",)) is not None for r in rows):
        columns += list(POINT_TO_MESH_COLUMNS)
    if reference:
        columns += list(REFERENCE_COLUMNS)
    return columns


def markdown_row(name: str, metrics: Mapping, columns=None, digits: int = 2) -> str:
    """One Markdown table row: ``| name | acc | comp | ratio | ... |``."""
    columns = table_columns([metrics]) if columns is None else columns
    cells = [str(name)] + [format_value(lookup(metrics, path), digits) for _, path in columns]
    return "| " + " | ".join(cells) + " |"


def markdown_table(rows, reference: bool = True, digits: int = 2, name_title: str = "run", gt_label: str | None = None, mean_row: bool = False) -> str:
    """A Markdown table of metrics.

    rows: mapping name -> metrics dict, or a list of (name, metrics) pairs; reference: add the
    reference evaluation's swapped figures; name_title: first column title; gt_label: a line
    naming the ground truth the numbers are on (e.g. "GT culled by virtual cameras");
    mean_row: append the mean over rows -> str (lines joined by newlines, trailing newline).
    """
    items = list(rows.items()) if isinstance(rows, Mapping) else [(n, m) for n, m in rows]
    if not items:
        raise ValueError("markdown_table: no rows")
    if mean_row:
        items.append(("mean", mean_metrics([m for _, m in items])))
    columns = table_columns([m for _, m in items], reference)
    lines = []
    if gt_label:
        lines += [f"Ground truth: {gt_label}.", ""]
    lines.append("| " + " | ".join([name_title] + [title for title, _ in columns]) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * len(columns)) + "|")
    lines += [markdown_row(name, metrics, columns, digits) for name, metrics in items]
    ceilings = [m["sampling_ceiling_ratio"] for _, m in items if isinstance(m.get("sampling_ceiling_ratio"), (int, float))]
    if ceilings and min(ceilings) < 99.5:
        lines += ["", f"A perfect reconstruction scores at most {min(ceilings):.2f} % Comp ratio here (`sampling_ceiling_ratio`: the GT's own second sampling at these points per mesh); p2m has no such ceiling."]
    if any(name == "p2m Acc (cm)" for name, _ in columns):
        lines += ["", "p2m: the same metrics from exact point-to-mesh distances (no point-sampling floor; the paper's Acc / Comp / Comp ratio are point-to-point)."]
    if reference:
        lines += ["", "ref.: the reference evaluation's swapped figures (its Acc is our Comp, its Comp our Acc, its Comp ratio the share of reconstructed points within the threshold of GT), as printed in published tables."]
    return "\n".join(lines) + "\n"


def mean_metrics(runs: Iterable[Mapping]) -> dict:
    """Mean of every numeric field (nested dicts too) over runs, e.g. the 5 trials of a scene.

    A field missing from some runs is averaged over the runs that have it; booleans and strings
    are dropped. -> dict of the same nesting.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("mean_metrics: no runs")
    out: dict = {}
    keys = []
    for run in runs:
        keys += [k for k in run if k not in keys]
    for key in keys:
        values = [run[key] for run in runs if key in run]
        if all(isinstance(v, Mapping) for v in values):
            out[key] = mean_metrics(values)
        elif all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) for v in values):
            out[key] = float(np.mean(np.asarray(values, np.float64)))
    return out


def to_json_ready(value):
    """numpy scalars / arrays to Python; non-finite floats to None (strict JSON has no inf)."""
    if isinstance(value, Mapping):
        return {str(k): to_json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json_ready(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def write_metrics_json(metrics: Mapping, path: str | Path) -> Path:
    """Write a metrics dict as strict JSON (inf / nan as null; an empty reconstruction keeps
    ``recon_empty: true``), creating parent folders. -> the path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_json_ready(metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path


def read_metrics_json(path: str | Path) -> dict:
    """Read a file written by ``write_metrics_json``; a clear error names a missing or bad file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"metrics file {path} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"metrics file {path} is not valid JSON: {err}") from err
