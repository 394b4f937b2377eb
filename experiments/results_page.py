"""docs/RESULTS.md from the committed job folders (``make results``): no run, report-only.

Each section is one experiment's table, rebuilt from its jobs under ``experiments/results/<name>``
(the experiment's own ``--report-only``) or, for the benchmark tables that have no jobs, read as the
experiment wrote it. Below each: the command that fills or refreshes it and the code fingerprints
(``metrics.json`` ``code_fingerprint``) its runs recorded. A table row with fewer runs than
``TRIALS`` shows "-" in its statistics cells (the value of the runs there is in parentheses) and
the section names the command that fills it.

    python experiments/results_page.py            # rewrites docs/RESULTS.md
    python experiments/results_page.py --check    # exit 1 if docs/RESULTS.md is not what it would write
"""

from __future__ import annotations

import argparse
import collections
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
PAGE = HERE.parent / "docs" / "RESULTS.md"
TRIALS = 5  # the runs a statistics cell needs (the paper: 5 trials)

# (title, folder under results/, table file in it, the script and arguments that rebuild it report-only
# (None: a table whose jobs do not hold what it reads: a benchmark, or timing.json left out of the
# committed jobs), the command that fills it, what it is)
SECTIONS = [
    ("`make demo`: the two planners", "demo_planners", "demo_planners.md", ["demo_planners.py"], "python experiments/demo_planners.py",
     "procedural:room, demo preset, 300 steps, seeds 0-4; the demo preset flies ours (planning.variant=efficient) since issue 37."),
    ("Ablation (the paper's Table 3 on our scenes)", "ablation", "ablation.md", ["ablation.py"], "python experiments/ablation.py",
     "procedural:room and procedural:office, demo preset, 300 steps, 5 trials; NARUTO (full) is the paper's planner (the jobs predate the demo preset's switch)."),
    ("E-RRT (the paper's Table 4)", "rrt_ablation", "rrt_ablation.md", None, "python experiments/rrt_ablation.py",
     "50 seeded start-goal pairs per scene on the GT SDF volume (0.1 m), 20,000 iterations, 32,768 nodes; a benchmark, no run jobs."),
    ("Neural SLAM block (the paper's Table 2)", "slam", "slam.md", ["slam.py", "--scenes", "procedural:room,procedural:office", "--trials", "1"], "python experiments/slam.py --scenes procedural:room,procedural:office --trials 5",
     "procedural:room and procedural:office, demo preset (the paper's planner then), 300 steps, one seed a row so far; ATE without alignment."),
    ("Runtime (the paper's runtime figure)", "runtime", "runtime.md", None, "python experiments/runtime.py --trials 5",
     "procedural:office, demo preset (the paper's planner then), 300 steps, one run (its timing.json is not among the committed jobs, so this table is kept as the run wrote it), the 2-core CPU machine; the paper: one V100."),
    ("Open, holey and large scenes: outside poses, the observed mesh, the done rule (issue 37)", "done_rule", "table.md", ["done_rule.py"],
     "python experiments/done_rule.py --set planning.variant=efficient", "1000 steps, demo preset, ours, seeds 0-2 per scene; the done rule replayed on each full-budget run."),
    ("Sealed and turned rooms: the observed mesh against the whole extraction (issue 37)", "observed_mesh", "table.md", ["done_rule.py", "--scenes", "procedural:room:0:sealed_space;procedural:room:0:yaw,open_side"],
     "python experiments/done_rule.py --scenes 'procedural:room:0:sealed_space;procedural:room:0:yaw,open_side' --every 1000 --set planning.variant=efficient --out experiments/results/observed_mesh",
     "1000 steps, demo preset, ours, seeds 0-2 per scene; one completion snapshot (step 1000), so its P / rule columns are no done-rule check (the table above is)."),
]


def rebuild(folder: str, script: list[str] | None) -> None:
    """Rewrite one experiment's table in place from its committed jobs (``--report-only``; no run)."""
    if script is None or not (RESULTS / folder).is_dir():
        return
    args = [sys.executable, str(HERE / script[0]), *script[1:], "--report-only", "--out", str(RESULTS / folder)]
    done = subprocess.run(args, cwd=HERE, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"results_page: {' '.join(script)} --report-only failed:\n{done.stderr[-2000:]}")


def fingerprints(folder: Path) -> str:
    """The code fingerprints the folder's runs recorded, most used first. -> 'abc (5), unrecorded (2)'."""
    counts = collections.Counter()
    for metrics in sorted(folder.rglob("metrics.json")):  # one a run (a done_rule run's reading.json repeats it)
        counts[json.loads(metrics.read_text()).get("code_fingerprint") or "unrecorded"] += 1
    return ", ".join(f"`{k}` ({n})" if k != "unrecorded" else f"unrecorded ({n})" for k, n in counts.most_common()) or "none"


def mark_thin_rows(table: str) -> tuple[str, int]:
    """Rows of a Markdown table whose ``runs`` column is below ``TRIALS``: their statistics cells
    (a mean ± std [interval], or a one-run decimal value) become '- (value)'; counts stay. -> (table,
    rows marked)."""
    lines = table.splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")] if lines else []
    if "runs" not in header:
        return table, 0
    col, marked, out = header.index("runs"), 0, lines[:2]
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        try:
            thin = int(cells[col]) < TRIALS
        except (ValueError, IndexError):
            thin = False
        if thin:
            marked += 1
            cells = [f"- ({c})" if i > col and _statistic(c) else c for i, c in enumerate(cells)]
            line = "| " + " | ".join(cells) + " |"
        out.append(line)
    return "\n".join(out), marked


def _statistic(cell: str) -> bool:
    """Whether a table cell holds a statistic (a '±' cell or a decimal number), not a count or a word."""
    if "±" in cell:
        return True
    try:
        float(cell)
    except ValueError:
        return False
    return "." in cell


def section(title: str, folder: str, table_file: str, command: str, what: str) -> str:
    """One section of the page: title, what, the table (or the command that makes it), its code."""
    path = RESULTS / folder / table_file
    lines = [f"## {title}", "", what, ""]
    if not path.is_file():
        return "\n".join([*lines, f"- (no jobs yet: `{command}`)", ""])
    text = path.read_text().strip()
    table, _, notes = text.partition("\n\n")
    table, thin = mark_thin_rows(table)
    lines += [table, ""]
    if notes:
        lines += [notes.strip(), ""]
    lines.append(f"Made by `{command}`" + (f"; {thin} row(s) with fewer than {TRIALS} runs show '-' (their runs' values in parentheses): the same command with `--trials {TRIALS}` fills them." if thin else "."))
    lines += [f"Code (runs per fingerprint): {fingerprints(RESULTS / folder)}.", ""]
    return "\n".join(lines)


def page() -> str:
    """The whole of docs/RESULTS.md."""
    head = [
        "# Results",
        "",
        "What narutojax scores today, on the built-in procedural scenes, each table rebuilt by `make results` from the job",
        "folders committed under `experiments/results/` (no run). Ours: the 2-core CPU machine unless a table says",
        "otherwise. Cells: mean ± sample std [95 % t interval of the mean] over trials. GT: the procedural scene meshes;",
        "Acc = reconstruction -> GT, Comp = GT -> reconstruction, Comp ratio = % of GT points within 5 cm (SPEC section 7).",
        "The paper's figures (Replica / MP3D, V100) sit beside ours where a table has them. How these numbers came to be,",
        "session by session: [HISTORY.md](HISTORY.md).",
        "",
    ]
    body = [section(title, folder, table, command, what) for title, folder, table, _, command, what in SECTIONS]
    return "\n".join(head) + "\n" + "\n".join(body)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="docs/RESULTS.md from the committed jobs (no run)")
    p.add_argument("--check", action="store_true", help="exit 1 if docs/RESULTS.md differs from what this would write")
    args = p.parse_args(argv)
    for _, folder, _, script, _, _ in SECTIONS:  # the experiments' own tables, rebuilt from their jobs
        rebuild(folder, script)
    text = page()
    if args.check:
        same = PAGE.is_file() and PAGE.read_text() == text
        print("docs/RESULTS.md is up to date" if same else "docs/RESULTS.md is stale: run make results")
        return 0 if same else 1
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
