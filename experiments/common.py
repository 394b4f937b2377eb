"""Shared pieces of the experiment scripts: arguments, the sweep, Markdown / CSV tables."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from narutojax import sweep  # noqa: E402

RESULTS = ROOT / "results"


def parser(name: str, default_scenes: str, default_steps: int, default_trials: int = 5) -> argparse.ArgumentParser:
    """Arguments every experiment takes: --scenes, --trials (5 by default: the tables report 95 % intervals
    over trials), --steps, --workers, --ray, --preset, --set, --out."""
    p = argparse.ArgumentParser(description=f"narutojax experiment: {name}")
    p.add_argument("--scenes", default=default_scenes, help="comma list of scene specs")
    p.add_argument("--trials", type=int, default=default_trials, help="trials (seeds 0 .. trials - 1) per scene and variant")
    p.add_argument("--steps", type=int, default=default_steps, help="active steps (passive: frames) per run")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (with --ray local: the local cluster's CPUs)")
    p.add_argument("--ray", metavar="local|ADDRESS", default=None, help="run the jobs on Ray: 'local' starts a cluster on 127.0.0.1, an address (host:port, ray://host:port, auto) joins one; needs pip install 'narutojax[cluster]'")
    p.add_argument("--preset", default="demo", help="config preset: demo, debug, replica, mp3d")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--out", default=str(RESULTS / name), help="output folder")
    p.add_argument("--report-only", action="store_true", help="write the tables from the finished jobs only; run nothing")
    return p


def run_sweep(args, variants: list[str]) -> list[dict]:
    """Run (or reuse) every job of the sweep; failed jobs are printed and left out."""
    scenes = [s for s in args.scenes.split(",") if s]
    jobs = sweep.make_jobs(scenes, args.trials, variants, args.steps, Path(args.out) / "jobs", args.preset, args.overrides)
    for job in jobs:  # config.assemble (through sweep.job_config): a bad --preset / --set stops here, not in every worker
        sweep.job_config(job)
    if getattr(args, "report_only", False):
        done = [r for r in (sweep.finished(job) for job in jobs) if r is not None]
        print(f"report only: {len(done)} of {len(jobs)} jobs finished", file=sys.stderr)
        return done
    results = run_jobs(args, jobs)
    for res in results:
        if res["status"] == "failed":
            print(f"job failed: {res['job']['scene']} {res['job']['variant']} trial {res['job']['trial']}: {res['error']}", file=sys.stderr)
    return [r for r in results if r["status"] != "failed"]


def row_results(args, name: str, jobs: list[dict]) -> list[dict]:
    """The finished results of one table row's jobs: with ``--report-only`` the jobs already finished,
    else run (or reuse) them; failed jobs are printed under the row's name and left out."""
    if args.report_only:
        return [r for r in (sweep.finished(j) for j in jobs) if r is not None]
    results = run_jobs(args, jobs)
    for res in results:
        if res["status"] == "failed":
            print(f"job failed: {name} trial {res['job']['trial']}: {res['error']}", file=sys.stderr)
    return [r for r in results if r["status"] != "failed"]


def chosen_rows(rows: list[tuple], names: str) -> list[tuple]:
    """The rows (tuples whose first item is the name) named in a comma list, in table order;
    SystemExit names any unknown one."""
    wanted = names.split(",")
    unknown = set(wanted) - {r[0] for r in rows}
    if unknown:
        raise SystemExit(f"unknown row(s) {', '.join(sorted(unknown))}; known: {', '.join(r[0] for r in rows)}")
    return [r for r in rows if r[0] in wanted]


def run_jobs(args, jobs: list[dict]) -> list[dict]:
    """Run a job list where the arguments say: on Ray with ``--ray local|ADDRESS`` (one cluster for the
    whole script, connected on the first call), else in ``--workers`` local processes. -> results in job order."""
    if getattr(args, "ray", None):
        sweep.init_ray(args.ray, num_cpus=args.workers)  # no-op once connected; Ray shuts down at exit
        return sweep.run_ray(jobs)
    return sweep.run_local(jobs, workers=args.workers)


@dataclass(frozen=True)
class Summary:
    """Mean, sample std (ddof 1), two-sided 95 % t confidence interval of the mean, and count."""

    mean: float
    std: float
    lo: float
    hi: float
    n: int

    def cell(self, digits: int = 2) -> str:
        """'mean ± std [lo, hi]' for a Markdown table (n < 2: the mean alone)."""
        if self.n == 0:
            return "n/a"
        if self.n < 2:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def summarise(values, level: float = 0.95) -> Summary:
    """The statistics every table reports: finite values -> Summary (t interval; n < 2: no interval)."""
    vals = _finite(values)
    n = len(vals)
    if n == 0:
        return Summary(math.nan, math.nan, math.nan, math.nan, 0)
    mean = sum(vals) / n
    if n < 2:
        return Summary(mean, math.nan, math.nan, math.nan, 1)
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1))
    from scipy import stats

    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return Summary(mean, std, mean - half, mean + half, n)


def paired(a, b, level: float = 0.95) -> Summary:
    """Summary of the per-pair differences a_i - b_i (pairs where both are finite)."""
    return summarise([x - y for x, y in zip(a, b) if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)], level)


def paired_with(by_key: dict, keys: list[tuple], baseline: str, field: str = "completion_ratio") -> tuple[Summary, list[tuple]]:
    """A row's paired difference against a baseline variant. by_key: {(scene, variant, trial): metrics
    dict}; keys: the row's (scene, variant, trial) keys; baseline: the variant each key is paired with
    (same scene and trial). -> (``paired`` Summary of field(row) - field(baseline), the keys that have
    a baseline run)."""
    pairs = [k for k in keys if (k[0], baseline, k[2]) in by_key]
    diff = paired([by_key[k].get(field) for k in pairs], [by_key[(k[0], baseline, k[2])].get(field) for k in pairs])
    return diff, pairs


def compare(a: Summary, b: Summary) -> str:
    """'higher' / 'lower' (a against b) only where the 95 % intervals do not overlap, else 'inconclusive'."""
    if a.n < 2 or b.n < 2:
        return "inconclusive"
    if a.lo > b.hi:
        return "higher"
    if a.hi < b.lo:
        return "lower"
    return "inconclusive"


def code_match(runs: list[dict], baselines: list[dict]) -> str:
    """Whether paired runs came from the same sources (metrics.json ``code_fingerprint``,
    ``narutojax.provenance``): runs and baselines are metrics dicts in pair order. -> "same" (every
    pair shares one), "differs (k of n)" (k pairs do not), or "unrecorded (k of n)" (k pairs lack a
    fingerprint: runs older than the field). Runs that record ``encoding_kernel`` differ also where
    their kernels do; a run older than that field matches either kernel. A paired difference across
    other code measures more than the row's switch."""
    pairs = list(zip(runs, baselines))
    unknown = sum(1 for a, b in pairs if not a.get("code_fingerprint") or not b.get("code_fingerprint"))
    differ = sum(1 for a, b in pairs if a.get("code_fingerprint") and b.get("code_fingerprint") and not _same_program(a, b))
    if unknown:
        return f"unrecorded ({unknown} of {len(pairs)})" + (f", differs ({differ})" if differ else "")
    return f"differs ({differ} of {len(pairs)})" if differ else "same"


def _same_program(a: dict, b: dict) -> bool:
    """Whether two runs' metrics share their sources and, where both record it, their hash-encoding
    kernel (the native and XLA kernels agree up to float rounding, which over a run changes the
    trajectory)."""
    kernels = (a.get("encoding_kernel"), b.get("encoding_kernel"))
    return a["code_fingerprint"] == b["code_fingerprint"] and (None in kernels or kernels[0] == kernels[1])


def paired_call(diff: Summary) -> str:
    """The call on a paired difference a - b: 'higher' / 'lower' only where its 95 % interval
    excludes 0, else 'inconclusive' (also with fewer than 2 pairs)."""
    if diff.n < 2:
        return "inconclusive"
    return "higher" if diff.lo > 0 else "lower" if diff.hi < 0 else "inconclusive"


def metric_cells(runs: list[dict], keys=("completion_ratio", "accuracy_cm", "completion_cm")) -> list[str]:
    """One ``Summary.cell`` per metrics.json key over runs (a list of metrics dicts)."""
    return [summarise(m.get(k) for m in runs).cell() for k in keys]


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (floats with 2 decimals), without a trailing newline."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row) + " |")
    return "\n".join(lines)


def write_table(out: Path, name: str, header: list[str], rows: list[list], notes: str = "") -> Path:
    """Write ``<out>/<name>.md`` and ``<out>/<name>.csv``; returns the Markdown path."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / f"{name}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)
    text = markdown_table(header, rows) + "\n" + (f"\n{notes}\n" if notes else "")
    (out / f"{name}.md").write_text(text)
    print(text)
    return out / f"{name}.md"
