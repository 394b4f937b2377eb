"""A small run folder for the viewer tests, written directly (no run): a real scene mesh (the
procedural room without its ceiling, so that a view from above sees in) as mesh.ply, its half with
x below the middle as the step-5 snapshot, a 10-step circle of poses looking at the room's centre
(TUM), records with Observe steps, a sigma^2 grid, a completion curve and planner goals (none
yet at step 5, one at step 10 with two valid look-at targets)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

STEPS = 10
SNAPSHOT_STEP = 5


def write_run(out: Path, spec: str = "procedural:room:0:open_ceiling") -> Path:
    """Write the run folder ``out`` (created) -> out."""
    import trimesh

    from narutojax import config as C
    from narutojax import geometry, scenes, trajectories
    from narutojax.cli import write_scene_mesh
    from narutojax.planning.protocol import MOVE, OBSERVE

    out = Path(out)
    (out / "snapshots").mkdir(parents=True, exist_ok=True)
    cfg = C.debug()
    C.save(cfg, out / "config.json")
    scene = scenes.load(spec)
    write_scene_mesh(scene, out / "mesh.ply")
    full = trimesh.load(out / "mesh.ply", force="mesh", process=False)
    bound = np.asarray(scene.bound, np.float64)
    centre = bound.mean(axis=1)
    half = full.triangles_center[:, 0] < centre[0]
    full.update_faces(half)
    full.remove_unreferenced_vertices()
    full.export(out / "snapshots" / f"mesh_{SNAPSHOT_STEP:05d}.ply")
    angles = np.linspace(0.0, 1.5 * np.pi, STEPS + 1)
    radius = 0.3 * float(np.min(bound[:2, 1] - bound[:2, 0]))
    eyes = centre + np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros_like(angles)], axis=1)
    eyes[:, 2] = 1.4
    target = np.array([centre[0], centre[1], 1.2])
    poses = np.stack([np.asarray(geometry.look_at(e, target), np.float32) for e in eyes])
    trajectories.write_tum(out / "trajectory.txt", poses)
    actions = np.full(STEPS, MOVE, np.int32)
    actions[[2, 3, 7]] = OBSERVE  # two stops: steps 2-3 (from pose 2) and step 7 (from pose 7)
    np.savez(out / "records.npz", pose=poses[1:], action=actions, uncertainty_sum=np.linspace(100.0, 20.0, STEPS).astype(np.float32))
    voxel = 0.25
    shape = tuple(int(np.ceil((hi - lo) / voxel)) + 1 for lo, hi in bound)
    rng = np.random.default_rng(0)
    sigma2 = np.full(shape, 1.0, np.float32)
    observed = rng.random(shape) < 0.03  # a sparse set of observed vertices, not to hide the mesh
    sigma2[observed] = rng.uniform(0.01, 0.5, int(observed.sum()))
    np.savez(out / "uncertainty.npz", sigma2=sigma2, origin=bound[:, 0].astype(np.float32), voxel=np.float32(voxel), initial_sigma2=np.float32(1.0))
    targets = np.stack([centre + [1.0, 0.5, -0.2], centre + [-1.0, 0.8, 0.1], centre + [0.0, 0.0, 0.0]]).astype(np.float32)
    np.savez(
        out / "goals.npz", step=np.array([SNAPSHOT_STEP, STEPS]), goal=np.stack([np.full(3, np.nan), centre + [0.5, -0.5, 0.0]]).astype(np.float32),
        targets=np.stack([targets, targets]), target_valid=np.array([[True, True, False], [True, True, False]]),
    )
    metrics = {"steps": STEPS, "completion_curve": {"steps": [SNAPSHOT_STEP, STEPS], "ratio": [45.0, 90.0]}}
    (out / "metrics.json").write_text(json.dumps(metrics))
    return out
