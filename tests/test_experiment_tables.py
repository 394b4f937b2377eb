"""The summary tables of the experiment scripts (seed_table, results_table, trajectory_length, runtime,
grid_vs_net): their mean ± std [95 % t interval] cells and calls, by hand, on planted results."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))

import common  # noqa: E402


def test_seed_table_summarises_each_reading_and_counts_runs_holding_the_bar(tmp_path):
    """Three planted evals: the means by hand, the p2p floor shown, and the bar counted per reading."""
    import seed_table

    files = []
    for i, (p2p, acc, p2m, acc_m) in enumerate([(93.0, 2.6, 95.5, 1.0), (96.0, 2.4, 96.5, 0.9), (95.0, 2.0, 94.0, 1.1)]):
        path = tmp_path / f"eval{i}.json"
        path.write_text(json.dumps({"completion_ratio": p2p, "accuracy_cm": acc, "sampling_ceiling_ratio": 98.7, "point_to_mesh": {"completion_ratio": p2m, "accuracy_cm": acc_m}}))
        files.append(str(path))
    groups = seed_table.load_groups(["apt=" + ",".join(files)])
    (row,) = seed_table.table_rows(groups, bar=95.0, acc_bar=2.5)
    assert row[:2] == ["apt", 3]
    assert row[2] == common.summarise([93.0, 96.0, 95.0]).cell() and row[2].startswith("94.67 ± 1.53")
    assert row[4].startswith("95.33 ± 1.26") and row[6].startswith("98.70 ± 0.00")  # p2m ratio; the same floor thrice
    assert row[7:] == ["2 of 3", "2 of 3"]  # p2p: runs 1 and 2 (run 0 below 95 %); p2m: runs 0 and 1
    assert len(row) == 9  # one setting: nothing to compare with
    # a second setting is compared with the first: higher only where the 95 % intervals separate
    for name, values in (("same", [94.0, 95.5, 94.5]), ("up", [99.0, 99.2, 99.1])):
        for i, v in enumerate(values):
            (tmp_path / f"{name}{i}.json").write_text(json.dumps({"completion_ratio": v, "point_to_mesh": {"completion_ratio": v}}))
    specs = ["apt=" + ",".join(files)] + [f"{n}=" + ",".join(str(tmp_path / f"{n}{i}.json") for i in range(3)) for n in ("same", "up")]
    first, same, up = seed_table.table_rows(seed_table.load_groups(specs), bar=95.0, acc_bar=2.5)
    assert first[9:] == ["(first)", "(first)"]
    assert same[9:] == ["+0.00, inconclusive", "-0.67, inconclusive"]  # 94.67 against 94.67; 94.67 against p2m's 95.33
    assert up[9] == "+4.43, higher" and up[10] == "+3.77, higher"  # [98.85, 99.35] lies above [90.87, 98.46]
    (tmp_path / "old.json").write_text(json.dumps({"completion_ratio": 90.0}))  # a run older than point_to_mesh
    _, newer = seed_table.table_rows(seed_table.load_groups([f"old={tmp_path / 'old.json'}", specs[2]]), bar=95.0, acc_bar=2.5)
    assert newer[9:] == ["+9.10, inconclusive", "n/a"]  # one run has no interval; nothing to compare p2m with
    with pytest.raises(SystemExit, match="LABEL=EVAL.json"):
        seed_table.load_groups(["no-equals-sign"])
    with pytest.raises(SystemExit, match="no such eval file"):
        seed_table.load_groups([f"x={tmp_path / 'missing.json'}"])


def _planted(scene: str, variant: str, trial: int, **metrics) -> dict:
    return {"job": {"scene": scene, "variant": variant, "trial": trial}, "metrics": metrics}


def test_results_trajectory_runtime_and_grid_tables_give_intervals_over_trials():
    """The tables besides the ablation's: mean ± std [95 % t interval] cells (``common.summarise``), by hand."""
    import grid_vs_net
    import results_table
    import runtime
    import trajectory_length

    room, office = "procedural:room", "procedural:office"
    results = [_planted(room, "full", t, accuracy_cm=a, completion_cm=2.0, completion_ratio=r, mad_cm=1.0, reference_swapped={"acc_cm": 2.0, "comp_cm": a, "comp_ratio": 90.0})
               for t, (a, r) in enumerate([(1.5, 95.0), (1.7, 97.0)])] + [_planted(office, "full", 0, accuracy_cm=2.0, completion_cm=3.0, completion_ratio=90.0, mad_cm=1.5)]
    rows = results_table.report_rows(results, [room, office])
    assert len(rows[0]) == len(results_table.HEADER) and [r[:2] for r in rows] == [[room, 2], [office, 1], ["all scenes", 3]]
    # room Acc 1.5, 1.7: mean 1.60, std 0.14, t(1) 12.706 x 0.1 -> [0.33, 2.87]; ratio 95, 97: 96.00 ± 1.41 [83.29, 108.71]
    assert rows[0][2] == "1.60 ± 0.14 [0.33, 2.87]" and rows[0][4] == "96.00 ± 1.41 [83.29, 108.71]" and rows[0][8] == "90.00 ± 0.00 [90.00, 90.00]"
    assert rows[1][2] == "2.00" and rows[1][6] == "n/a"  # one run: its value; no reference figures recorded
    assert rows[2][4] == common.summarise([95.0, 97.0, 90.0]).cell()

    walks = [_planted(room, v, t, trajectory_length_m=length, completion_ratio=ratio) for v, t, length, ratio in
             [("passive", 0, 25.0, 93.0), ("passive", 1, 25.0, 94.0), ("passive", 2, 25.0, 93.5), ("full", 0, 11.0, 96.0), ("full", 1, 12.0, 96.5), ("full", 2, 13.0, 96.6)]]
    orbit, naruto = trajectory_length.report_rows(walks, [room])
    assert orbit[:5] == [room, "passive orbit", 3, "25.00 ± 0.00 [25.00, 25.00]", "93.50 ± 0.50 [92.26, 94.74]"] and orbit[5:] == ["", ""]
    # differences 3.0, 2.5, 3.1: mean 2.87, std 0.32, t(2) 4.303 -> [2.07, 3.67], above 0
    assert naruto[3] == "12.00 ± 1.00 [9.52, 14.48]" and naruto[5] == "2.87 ± 0.32 [2.07, 3.67]" and naruto[6] == "higher"

    timing_rows = runtime.report_rows([{"sim_ms_per_frame": 5.0, "sim_frames": 300, "note": "x"}, {"sim_ms_per_frame": 7.0, "sim_frames": 300}])
    assert [r[0] for r in timing_rows] == ["sim_frames", "sim_ms_per_frame"]  # numbers only
    assert timing_rows[1] == ["sim_ms_per_frame", 2, "6.00 ± 1.41 [-6.71, 18.71]", 24.4]

    runs = [{"scene": room, "variant": v, "trial": t, "log_unc": u, "ratio": r, "acc": 1.6} for v, t, u, r in
            [("full", 0, 7.0, 96.0), ("full", 1, 7.2, 95.0), ("uncertainty-net", 0, 8.0, 93.0), ("uncertainty-net", 1, 8.4, 92.5)]]
    rows = grid_vs_net.report_rows(runs)
    assert rows[0] == [f"Grid {room} t0", 1, 7.0, 96.0, 1.6, "", ""] and len(rows) == 6
    grid, net = rows[4:]
    assert grid[:3] == [f"Grid {room}, all trials", 2, "7.10 ± 0.14 [5.83, 8.37]"] and grid[5:] == ["", ""]
    assert net[3] == "92.75 ± 0.35 [89.57, 95.93]" and net[5] == "-2.75 ± 0.35 [-5.93, 0.43]" and net[6] == "inconclusive"  # -3.0, -2.5: t(1) 12.706 x 0.25
