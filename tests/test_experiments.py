"""The experiment scripts' statistics and reports (no runs: finished jobs are planted), and the
passive scans' completion snapshots."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from narutojax import sweep

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))

import common  # noqa: E402
import efficiency  # noqa: E402


def test_summary_interval_and_paired_difference_by_hand():
    s = common.summarise([1.0, 2.0, 3.0, 4.0])
    assert s.mean == 2.5 and s.n == 4
    assert s.std == pytest.approx(math.sqrt(5.0 / 3.0))
    half = 3.182446305284263 * s.std / 2.0  # t(0.975, 3)
    assert (s.lo, s.hi) == (pytest.approx(2.5 - half), pytest.approx(2.5 + half))
    assert common.summarise([7.0]).n == 1 and math.isnan(common.summarise([7.0]).lo)
    d = common.paired([3.0, 5.0, 4.0], [1.0, 2.0, 2.5])
    assert d.mean == pytest.approx((2 + 3 + 1.5) / 3) and d.lo > 0
    assert common.compare(common.summarise([1, 1.1, 0.9]), common.summarise([5, 5.1, 4.9])) == "lower"
    assert common.compare(common.summarise([1, 2, 3]), common.summarise([2, 3, 4])) == "inconclusive"


def test_area_under_the_curve():
    assert efficiency.area_under_curve([50, 100, 150], [40.0, 60.0, 80.0]) == pytest.approx(60.0)
    assert efficiency.area_under_curve([50], [70.0]) == 70.0


def _plant(jobs, curves):
    for job, (steps, ratio) in zip(jobs, curves):
        out = Path(job["out"])
        out.mkdir(parents=True)
        (out / "job.json").write_text(json.dumps(job))
        (out / "metrics.json").write_text(json.dumps({"completion_curve": {"steps": steps, "ratio": ratio}, "completion_ratio": ratio[-1]}))


@pytest.mark.slow
def test_efficiency_report_from_finished_jobs(tmp_path):
    scene, steps = "procedural:room", 100
    for name, variant, overrides in efficiency.METHODS[:2]:
        jobs = sweep.make_jobs([scene], 3, [variant], steps, tmp_path / "jobs" / name, "demo", [*overrides, "loop.snapshot_every=50"])
        base = 60.0 if name == "paper" else 70.0
        _plant(jobs, [([50, 100], [base + t, base + 20 + t]) for t in range(3)])
    subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "efficiency.py"), "--scenes", scene, "--trials", "3", "--steps", str(steps), "--methods", "paper,efficient", "--out", str(tmp_path), "--report-only"],
        check=True, capture_output=True, text=True, cwd=ROOT,
    )
    table = (tmp_path / "efficiency.md").read_text()
    assert "| procedural:room | paper | 3 | 61.0 ± 1.0" in table
    assert "efficient - paper (paired AUC) | 3 |" in table and "10.00 ± 0.00" in table
    assert (tmp_path / "efficiency_procedural_room.png").stat().st_size > 0


@pytest.mark.integration
def test_passive_scan_takes_completion_snapshots(tmp_path):
    from narutojax import config as C
    from narutojax.passive import run_passive

    cfg = C.assemble("procedural:room:1", "debug", ["loop.snapshot_every=5", "loop.chunk=5", "loop.eval_points=5000"])  # snapshots after a chunk, as in an active run
    metrics = run_passive(cfg, "orbit", 10, tmp_path)
    curve = metrics["completion_curve"]
    assert curve["steps"] == [5, 10] and len(curve["ratio"]) == 2
    assert all(0.0 <= r <= 100.0 for r in curve["ratio"]) and curve["ratio"][1] >= curve["ratio"][0] - 5.0
    assert np.isfinite(metrics["completion_ratio"])
    # the snapshot meshes are kept, as active runs keep theirs, and score what the curve says
    import trimesh

    from narutojax import scenes
    from narutojax.eval.evaluate import scene_mesh
    from narutojax.eval.metrics import evaluate_meshes

    assert sorted(f.name for f in (tmp_path / "snapshots").iterdir()) == ["mesh_00005.ply", "mesh_00010.ply"]
    last = trimesh.load(tmp_path / "snapshots" / "mesh_00010.ply", force="mesh", process=False)
    again = evaluate_meshes(last, scene_mesh(scenes.load(cfg.scene.spec, cfg.scene)), n_points=5000, seed=cfg.loop.seed)
    assert abs(again["completion_ratio"] - curve["ratio"][1]) < 0.5


def test_ray_flag_runs_the_job_list_on_ray(monkeypatch):
    seen = {}
    monkeypatch.setattr(sweep, "init_ray", lambda address, num_cpus=None: seen.update(address=address, cpus=num_cpus))
    monkeypatch.setattr(sweep, "run_ray", lambda jobs: seen.update(jobs=jobs) or [])
    monkeypatch.setattr(sweep, "run_local", lambda jobs, workers=2: pytest.fail("ran locally despite --ray"))
    args = common.parser("x", "procedural:room", 10).parse_args(["--ray", "local", "--workers", "2"])
    assert common.run_jobs(args, [{"job": 1}]) == []
    assert seen == {"address": "local", "cpus": 2, "jobs": [{"job": 1}]}
    assert common.parser("x", "procedural:room", 10).parse_args([]).ray is None  # default: local processes


@pytest.mark.slow
def test_ablation_report_pairs_each_variant_with_full(tmp_path):
    scene = "procedural:room"
    for variant, offset in (("full", 0.0), ("no-active-rays", -1.0)):
        jobs = sweep.make_jobs([scene], 3, [variant], 300, tmp_path / "jobs", "demo", [])
        for job, seed_ratio in zip(jobs, (95.0, 96.0, 97.5)):
            out = Path(job["out"])
            out.mkdir(parents=True)
            (out / "job.json").write_text(json.dumps(job))
            code = "bbbbbbbbbbbb" if variant != "full" and job["trial"] == 2 else "aaaaaaaaaaaa"  # one pair across other sources
            (out / "metrics.json").write_text(json.dumps({"completion_ratio": seed_ratio + offset - 0.1 * job["trial"] * (variant != "full"), "accuracy_cm": 1.6, "completion_cm": 1.9, "code_fingerprint": code}))
    subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "ablation.py"), "--scenes", scene, "--trials", "3", "--out", str(tmp_path), "--report-only"],
        check=True, capture_output=True, text=True, cwd=ROOT,
    )
    table = (tmp_path / "ablation.md").read_text()
    # full: 95, 96, 97.5 -> mean 96.17, std 1.26; w/o ActiveRay differs by -1.0, -1.1, -1.2 -> mean -1.10 +- 0.10, t interval [-1.35, -0.85]
    assert "| procedural:room | NARUTO (full) | 3 | 96.17 ± 1.26 [93.04, 99.29] |" in table
    assert "| -1.10 ± 0.10 [-1.35, -0.85] | lower | differs (1 of 3) |" in table
    assert "| procedural:room | passive mapping | 0 | n/a |" in table


def test_code_match_names_pairs_across_other_sources():
    same = [{"code_fingerprint": "a"}, {"code_fingerprint": "b"}]
    assert common.code_match(same, same) == "same"
    assert common.code_match(same, [{"code_fingerprint": "a"}, {"code_fingerprint": "c"}]) == "differs (1 of 2)"
    assert common.code_match(same, [{}, {"code_fingerprint": "c"}]) == "unrecorded (1 of 2), differs (1)"
    native, xla = {"code_fingerprint": "a", "encoding_kernel": "native"}, {"code_fingerprint": "a", "encoding_kernel": "xla"}
    assert common.code_match([native, native], [xla, {"code_fingerprint": "a"}]) == "differs (1 of 2)"  # kernels compared where both record one
    assert common.code_match([], []) == "same"


@pytest.mark.slow
def test_slam_report_lists_each_row_with_its_pose_error(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments"))
    import slam

    scene = "procedural:room"
    rows = {name: (variant, overrides) for name, _, variant, overrides in slam.ROWS}
    for name, ates in (("naruto-track-5mm", (1.0, 2.0)), ("dead-reckoning-5mm", (9.0, 11.0))):
        variant, overrides = rows[name]
        for job, ate in zip(sweep.make_jobs([scene], 2, [variant], 300, tmp_path / "jobs" / name, "demo", overrides), ates):
            out = Path(job["out"])
            out.mkdir(parents=True)
            (out / "job.json").write_text(json.dumps(job))
            (out / "metrics.json").write_text(json.dumps({"completion_ratio": 90.0, "accuracy_cm": 2.0, "completion_cm": 3.0, "ate_rmse_cm": ate, "gt_collisions": 1}))
    subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "slam.py"), "--scenes", scene, "--trials", "2", "--out", str(tmp_path), "--report-only",
         "--rows", "naruto-track-5mm,dead-reckoning-5mm"],
        check=True, capture_output=True, text=True, cwd=ROOT,
    )
    table = (tmp_path / "slam.md").read_text()
    # ATE 1, 2 -> mean 1.50, std 0.71, t interval 1.5 +- 12.706 x 0.5; 9, 11 -> 10.00 +- 1.41
    assert "| naruto-track-5mm | NARUTO, tracking, moves 5 mm / 0.5 deg, depth 5 mm | 2 | 90.00 ± 0.00" in table
    assert "| 1.50 ± 0.71 [-4.85, 7.85] | 2 |" in table
    assert "| 10.00 ± 1.41 [-2.71, 22.71] | 2 |" in table


def test_code_fingerprint_follows_the_sources_only(tmp_path, monkeypatch):
    from narutojax import provenance

    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "k.cc").write_text("int f();\n")

    def fingerprint():
        provenance.code_fingerprint.cache_clear()
        return provenance.code_fingerprint()

    monkeypatch.setattr(provenance, "PACKAGE", tmp_path)
    first = fingerprint()
    assert len(first) == 12 and fingerprint() == first
    (tmp_path / "notes.txt").write_text("not a source")  # other files and built extensions do not count
    (tmp_path / "_kernel.so").write_bytes(b"\x7fELF")
    assert fingerprint() == first
    (tmp_path / "sub" / "k.cc").write_text("int f(); // changed\n")
    assert fingerprint() != first
    provenance.code_fingerprint.cache_clear()


@pytest.mark.integration
def test_tracking_from_truth_reports_each_trackers_error(tmp_path):
    import tracking_from_truth

    # a tracker that never has enough pixels keeps the prior, here the true pose: exactly 0; Co-SLAM's
    # moves off it by the map's errors, but (the debug map after 3 frames) by less than 5 cm
    tracking_from_truth.main(["--scene", "procedural:room:1", "--preset", "debug", "--steps", "4", "--out", str(tmp_path),
                              "--tracker", "coslam:n_pixels=64,pool_pixels=128,iters=3", "--tracker", "stays:n_pixels=64,pool_pixels=128,iters=3,min_pixels=100000"])
    errors = {k: np.asarray(v) for k, v in json.loads((tmp_path / "tracking_from_truth.json").read_text()).items()}
    assert errors["stays"].shape == (3, 3) and np.all(errors["stays"][:, 0] == 0.0) and np.all(errors["stays"][:, 1] < 1e-9)
    assert np.all(errors["coslam"][:, 0] > 0) and np.all(errors["coslam"][:, 0] < 0.05) and np.all(errors["coslam"][:, 2] > 0.5)
    assert "| stays | 0.00 |" in (tmp_path / "tracking_from_truth.md").read_text()
    with pytest.raises(ValueError, match="--tracker"):
        tracking_from_truth.parse_tracker(":iters=3")


@pytest.mark.integration
def test_odometry_replay_follows_a_recorded_noisy_walk(tmp_path):
    import odometry_replay
    from scipy.spatial.transform import Rotation

    from narutojax import config as C
    from narutojax import geometry, scenes

    # a run folder: the agent commanded 3 cm / 2 deg moves toward a floor corner, each executed 5 mm / 0.5 deg off
    cfg = C.override(C.assemble("procedural:room:1", "debug"), ["tracking.enabled=true"])
    bound = np.asarray(scenes.load(cfg.scene.spec, cfg.scene).bound)
    rng = np.random.default_rng(0)
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec([0.0, np.radians(2.0), 0.0]).as_matrix()
    step[:3, 3] = [0.02, 0.0, 0.02]
    truth = [np.asarray(geometry.look_at(bound.mean(axis=1), bound[:, 0] + 0.2), np.float64)]
    for _ in range(7):
        noise = np.eye(4)
        noise[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, np.radians(0.5), 3)).as_matrix()
        noise[:3, 3] = rng.normal(0.0, 0.005, 3)
        truth.append(truth[-1] @ step @ noise)
    truth = np.stack(truth)
    believed = np.stack([truth[0] @ np.linalg.matrix_power(step, t) for t in range(8)])  # dead reckoning: what the agent thought
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    C.save(cfg, run_dir / "config.json")
    np.savez(run_dir / "records.npz", tracked_pose=believed, pose=np.concatenate([believed[1:], believed[-1:]]), gt_pose=np.concatenate([truth[1:], truth[-1:]]))
    odometry_replay.main([str(run_dir), "--variant", "", "--variant", "tracking.icp_keyframes=0", "--out", str(tmp_path / "out")])
    rows = json.loads((tmp_path / "out" / "odometry_replay.json").read_text())
    dead = np.sqrt(np.mean(np.sum((believed[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1))) * 100
    assert dead > 0.5
    for row in rows.values():  # the odometry recovers the executed moves that the commands missed
        assert row["ate_cm"] < 0.25 * dead, (rows, dead)
    assert "| tracking.icp_keyframes=0 |" in (tmp_path / "out" / "odometry_replay.md").read_text()
    with pytest.raises(SystemExit, match="records.npz"):
        odometry_replay.run_motion(tmp_path)


@pytest.mark.integration
def test_odometry_drift_tracks_a_walk_and_beats_dead_reckoning(tmp_path):
    import odometry_drift
    from scipy.spatial.transform import Rotation

    from narutojax import config as C
    from narutojax import geometry, scenes, trajectories

    # 8 poses 3 cm and 2 deg apart from the debug room's centre toward a floor corner (walls and floor in view)
    cfg = C.debug()
    bound = np.asarray(scenes.load(cfg.scene.spec, cfg.scene).bound)
    poses = [np.asarray(geometry.look_at(bound.mean(axis=1), bound[:, 0] + 0.2), np.float64)]
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec([0.0, np.radians(2.0), 0.0]).as_matrix()
    step[:3, 3] = [0.02, 0.0, 0.02]
    for _ in range(7):
        poses.append(poses[-1] @ step)
    walk = tmp_path / "walk.txt"
    trajectories.write_tum(walk, np.stack(poses))
    odometry_drift.main(["--scene", "procedural:room:1", "--preset", "debug", "--trajectory", str(walk), "--steps", "8", "--out", str(tmp_path),
                         "--noise", "0,0,0", "--noise", "0.005,0.5,0"])
    rows = json.loads((tmp_path / "odometry_drift.json").read_text())
    exact, noisy = rows["noise 0.0 m / 0.0 deg / depth 0.0 m"], rows["noise 0.005 m / 0.5 deg / depth 0.0 m"]
    assert exact["dead_reckoning_ate_cm"] == pytest.approx(0.0, abs=1e-4) and exact["ate_cm"] < 0.1
    assert noisy["dead_reckoning_ate_cm"] > 0.5 and noisy["ate_cm"] < 0.25 * noisy["dead_reckoning_ate_cm"], noisy
    assert "| noise 0.005 m / 0.5 deg / depth 0.0 m |" in (tmp_path / "odometry_drift.md").read_text()
    with pytest.raises(ValueError, match="--noise"):
        odometry_drift.parse_noise("0.1,0.2")


def _planted_missed_run(tmp_path, targets):
    """A 4 x 4 x 3 m box room; a camera at (1, 2, 1.5) looking at each of ``targets`` in turn
    (trajectory.txt); the reconstruction (mesh.ply and snapshots/mesh_00000.ply): the room without
    its y = 4 wall, and a 1 m slab 1.5 m in front of the first view."""
    import trimesh

    from narutojax import config as C
    from narutojax import trajectories
    from narutojax.geometry import look_at
    from narutojax.planning.box_scenes import box, box_room, merge

    vertices, faces, _ = box_room(size=(4.0, 4.0, 3.0))
    gt_path = tmp_path / "room.ply"
    trimesh.Trimesh(vertices, faces, process=False).export(gt_path)
    run = tmp_path / "run"
    (run / "snapshots").mkdir(parents=True)
    cfg = C.override(C.Config(), ["scene.spec=" + str(gt_path), "camera.downsample=8"])
    C.save(cfg, run / "config.json")
    poses = [np.asarray(look_at(np.array([1.0, 2.0, 1.5]), np.array(t)), np.float64) for t in targets]
    trajectories.write_tum(run / "trajectory.txt", np.stack(poses))
    keep = ~np.all(np.isclose(vertices[faces][:, :, 1], 4.0), axis=1)
    slab_v, slab_f = box(np.array([2.5, 1.5, 1.0], np.float32), np.array([2.52, 2.5, 2.0], np.float32))
    recon_v, recon_f = merge([(vertices, faces[keep]), (slab_v, slab_f)])
    recon_v, recon_f = trimesh.remesh.subdivide_to_size(recon_v, recon_f, max_edge=0.05)
    trimesh.Trimesh(recon_v, recon_f, process=False).export(run / "mesh.ply")
    trimesh.Trimesh(recon_v, recon_f, process=False).export(run / "snapshots" / "mesh_00000.ply")
    return run


@pytest.mark.slow
def test_missed_surface_splits_never_seen_culled_and_mapping_by_region(tmp_path):
    import missed_surface

    run = _planted_missed_run(tmp_path, [(4.0, 2.0, 1.5)])
    summary, a = missed_surface.split_missed(run, 20_000)
    p = a["points"]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    behind = np.isclose(x, 0.0, atol=1e-4)  # the wall behind the camera
    assert np.all(a["never_seen"][behind])
    shadow = np.isclose(x, 4.0, atol=1e-4) & (np.abs(y - 2.0) < 0.8) & (np.abs(z - 1.5) < 0.8)  # the slab's shadow on the far wall
    assert shadow.sum() > 100 and np.mean(a["culled"][shadow]) > 0.95
    far_wall = np.isclose(x, 4.0, atol=1e-4) & ((np.abs(y - 2.0) > 1.2) | (np.abs(z - 1.5) > 1.2)) & (y > 0.1) & (y < 3.9) & (z > 0.1) & (z < 2.9)
    assert not np.any(a["never_seen"][far_wall] | a["culled"][far_wall] | a["mapping"][far_wall])
    lost_wall = np.isclose(y, 4.0, atol=1e-4) & (x > 3.3) & (x < 3.9) & (z > 0.3) & (z < 2.7)  # seen, not reconstructed
    assert lost_wall.sum() > 20 and np.all(a["mapping"][lost_wall])
    total = summary["never_seen"] + summary["culled"] + summary["mapping"]
    assert abs(summary["completion_ratio"] + total - 100.0) < 0.05
    assert summary["seen_by_run_cameras"] < 50.0


@pytest.mark.slow
def test_missed_surface_at_a_snapshot_uses_the_poses_up_to_its_step_and_no_culling(tmp_path):
    import missed_surface

    run = _planted_missed_run(tmp_path, [(4.0, 2.0, 1.5), (1.0, 4.0, 1.5)])  # step 1 turns to the lost y = 4 wall
    final, f = missed_surface.split_missed(run, 20_000)
    at0, a = missed_surface.split_missed(run, 20_000, step=0)
    p = a["points"]
    lost = np.isclose(p[:, 1], 4.0, atol=1e-4) & (np.abs(p[:, 0] - 1.0) < 0.6) & (np.abs(p[:, 2] - 1.5) < 0.6)
    assert lost.sum() > 50
    assert np.all(a["never_seen"][lost]) and np.all(f["mapping"][lost])  # seen at step 1 only
    shadow = np.isclose(p[:, 0], 4.0, atol=1e-4) & (np.abs(p[:, 1] - 2.0) < 0.8) & (np.abs(p[:, 2] - 1.5) < 0.8)
    # the snapshot is scored uncropped: the slab's shadow counts as reconstructed; exact point-to-mesh
    # distances (the default) leave no gaps there
    assert not np.any(a["culled"]) and not np.any(a["mapping"][shadow] | a["never_seen"][shadow])
    assert np.mean(f["culled"][shadow]) > 0.95
    # to random samples (p2p) the same split holds but for the gaps of 40,000 samples on 70 m^2 of
    # reconstruction, about 4 cm apart
    at0_p2p, b = missed_surface.split_missed(run, 20_000, step=0, distance="p2p")
    assert at0_p2p["distance"] == "p2p" and at0["distance"] == "p2m"
    assert not np.any(b["culled"]) and np.mean(b["mapping"][shadow] | b["never_seen"][shadow]) < 0.03
    missed_p2m, missed_p2p = a["never_seen"] | a["mapping"], b["never_seen"] | b["mapping"]
    assert not np.any(missed_p2m & ~missed_p2p)  # a sample of a mesh is never closer than the mesh
    assert at0["step"] == 0 and final["step"] is None and at0["seen_by_run_cameras"] < final["seen_by_run_cameras"]
    with pytest.raises(SystemExit, match="mesh_00007.ply"):
        missed_surface.split_missed(run, 1000, step=7)


@pytest.mark.integration
def test_tracking_cost_replays_the_tracked_runs_true_path_with_true_poses(tmp_path):
    import tracking_cost

    from narutojax import trajectories

    tracking_cost.main(["--scenes", "procedural:room:1", "--preset", "debug", "--steps", "10", "--trials", "1", "--out", str(tmp_path), "--set", "loop.eval_points=3000", "--set", "loop.chunk=5",
                        "--set", "noise.translation_std=0.01"])
    folder = tmp_path / "procedural_room_1_s0"
    tracked_gt = trajectories.read_poses(folder / "tracked" / "trajectory_gt.txt")
    replayed = trajectories.read_poses(folder / "replayed" / "trajectory_gt.txt")
    # the same frames' poses (the replay's last move is a stay), now also the agent's own
    np.testing.assert_allclose(replayed[:10], tracked_gt[:10], atol=1e-5)
    np.testing.assert_allclose(trajectories.read_poses(folder / "replayed" / "trajectory_est.txt"), replayed, atol=1e-6)
    readings = {name: json.loads((folder / f"{name}.json").read_text()) for name in tracking_cost.RUNS}
    assert readings["tracked"]["ate_rmse_cm"] > 0 and readings["replayed"]["ate_rmse_cm"] == pytest.approx(0.0, abs=1e-6)
    assert "pose error: tracked - replayed" in (tmp_path / "table.md").read_text()
