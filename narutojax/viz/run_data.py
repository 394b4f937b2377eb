"""What the run viewer shows, read from a run folder (or grown chunk by chunk during a live run).

No viewer library here: ``RunData`` is plain NumPy, so an old run folder is read (and tested)
without the ``viewer`` extra. The viewer (``narutojax.viz.viewer``) draws it.

A run folder (SPEC section 8) gives: ``config.json`` (camera intrinsics for the frustums),
``trajectory.txt`` (TUM, the poses (T + 1, 4, 4)), and when present ``records.npz`` (action,
uncertainty_sum per step), ``mesh.ply`` (the final mesh, shown from step T on),
``snapshots/mesh_XXXXX.ply`` (the map at step XXXXX), ``uncertainty.npz`` (sigma^2 on the grid
vertices), ``metrics.json`` (its ``completion_curve``) and ``goals.npz`` (the planner's goal and
look-at targets at the end of each chunk, the planner's ``goal_sample`` hook).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REQUIRED = ("config.json", "trajectory.txt")


class ViewerMissing(ImportError):
    """The viewer extra is not installed (the message says how to install it)."""

_SNAPSHOT = re.compile(r"mesh_(\d+)\.ply$")


@dataclass
class RunData:
    """A run as the viewer sees it (host arrays, mutable so that a live run can grow it).

    poses: (T + 1, 4, 4) float64 camera-to-world (OpenCV camera), the start then one per step;
    actions: (T,) int32 planner actions or None; uncertainty_sum: (T,) float64 or None;
    meshes: step -> PLY path (snapshots, and the final mesh at step T); sigma2: the
    ``uncertainty.npz`` dict (sigma2 (nx, ny, nz), origin (3,), voxel (), initial_sigma2 ()) or None;
    completion: {"steps": [...], "ratio": [...]} (percent); fov: vertical field of view (radians);
    aspect: width / height; name: shown in the title; final: the run is finished.
    """

    poses: np.ndarray
    actions: np.ndarray | None = None
    uncertainty_sum: np.ndarray | None = None
    meshes: dict = field(default_factory=dict)
    sigma2: dict | None = None
    completion: dict = field(default_factory=lambda: {"steps": [], "ratio": []})
    fov: float = 1.0
    aspect: float = 4 / 3
    name: str = "run"
    final: bool = True
    goal_records: dict | None = None  # goals.npz: step (C,), goal (C, 3) NaN before the first, targets (C, L, 3), target_valid (C, L)

    @property
    def steps(self) -> int:
        """T, the number of steps (poses has T + 1 rows)."""
        return len(self.poses) - 1

    def mesh_step_at(self, t: int) -> int | None:
        """The step of the mesh shown at step ``t``: the latest mesh at or before ``t`` (None: none yet)."""
        earlier = [s for s in self.meshes if s <= t]
        return max(earlier) if earlier else None

    def goal_at(self, t: int) -> dict | None:
        """The planner's goal and valid look-at targets last sampled at or before step ``t``
        -> {"step", "goal" (3,) or None, "targets" (K, 3)}, or None without one."""
        if not self.goal_records or len(self.goal_records["step"]) == 0:
            return None
        rows = np.flatnonzero(np.asarray(self.goal_records["step"]) <= t)
        if len(rows) == 0:
            return None
        i = int(rows[-1])
        goal = np.asarray(self.goal_records["goal"][i], np.float64)
        targets = np.asarray(self.goal_records["targets"][i], np.float64)[np.asarray(self.goal_records["target_valid"][i], bool)]
        return {"step": int(self.goal_records["step"][i]), "goal": goal if np.all(np.isfinite(goal)) else None, "targets": targets}

    def add_goal(self, step: int, sample: dict) -> None:
        """Append one goal sample (the planner's ``goal_sample`` hook) taken after step ``step``."""
        rows = {"step": np.array([step]), **{k: np.asarray(v)[None] for k, v in sample.items()}}
        self.goal_records = rows if not self.goal_records else {k: np.concatenate([self.goal_records[k], rows[k]]) for k in rows}

    def stops(self) -> tuple[np.ndarray, np.ndarray]:
        """The observe stops (``eval.exploration.observe_stops``): where the agent stood and turned.
        -> (indices (S,) int into poses, look directions (S, 3): the camera's forward axis there)."""
        if self.actions is None or len(self.actions) == 0:
            return np.zeros(0, int), np.zeros((0, 3))
        from narutojax.planning.protocol import OBSERVE

        observe = np.asarray(self.actions)[: self.steps] == OBSERVE
        starts = np.flatnonzero(observe & ~np.concatenate([[False], observe[:-1]]))
        return starts, self.poses[starts, :3, 2]

    def extend(self, poses: np.ndarray, actions: np.ndarray | None = None, uncertainty_sum: np.ndarray | None = None) -> None:
        """Append one chunk: poses (C, 4, 4), actions (C,), uncertainty_sum (C,)."""
        self.poses = np.concatenate([self.poses, np.asarray(poses, np.float64).reshape(-1, 4, 4)])
        if actions is not None:
            self.actions = np.concatenate([self.actions if self.actions is not None else np.zeros(0, np.int32), np.asarray(actions, np.int32)])
        if uncertainty_sum is not None:
            prev = self.uncertainty_sum if self.uncertainty_sum is not None else np.zeros(0)
            self.uncertainty_sum = np.concatenate([prev, np.asarray(uncertainty_sum, np.float64)])


def camera_view(camera: dict) -> tuple[float, float]:
    """Vertical field of view (radians) and aspect of a config.json ``camera`` dict (width, height, fy)."""
    width, height, fy = float(camera.get("width", 640)), float(camera.get("height", 480)), float(camera.get("fy", 500.0))
    return 2.0 * float(np.arctan(0.5 * height / fy)), width / height


def snapshot_meshes(run_dir) -> dict:
    """step -> path of every ``snapshots/mesh_XXXXX.ply`` in a run folder."""
    folder = Path(run_dir) / "snapshots"
    found = {}
    for path in sorted(folder.glob("mesh_*.ply")) if folder.is_dir() else []:
        match = _SNAPSHOT.search(path.name)
        if match:
            found[int(match.group(1))] = path
    return found


def load_run(run_dir) -> RunData:
    """Read a run folder for the viewer; a folder that is not a run gets an error naming the missing file.
    -> RunData (final=True)."""
    from narutojax import trajectories

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    for name in REQUIRED:
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir}: no {name}; expected a run folder (narutojax run ... --out {run_dir})")
    config = json.loads((run_dir / "config.json").read_text())
    fov, aspect = camera_view(config.get("camera", {}))
    data = RunData(poses=trajectories.read_poses(run_dir / "trajectory.txt").astype(np.float64), fov=fov, aspect=aspect, name=config.get("name") or run_dir.name)
    if (run_dir / "records.npz").is_file():
        with np.load(run_dir / "records.npz") as rec:
            data.actions = np.asarray(rec["action"], np.int32) if "action" in rec.files else None
            data.uncertainty_sum = np.asarray(rec["uncertainty_sum"], np.float64) if "uncertainty_sum" in rec.files else None
    data.meshes = snapshot_meshes(run_dir)
    if (run_dir / "mesh.ply").is_file():
        data.meshes[data.steps] = run_dir / "mesh.ply"  # the final mesh supersedes a snapshot at step T
    if (run_dir / "uncertainty.npz").is_file():
        from narutojax.mapping import uncertainty_file

        data.sigma2 = uncertainty_file.load(run_dir / "uncertainty.npz")
    if (run_dir / "goals.npz").is_file():
        with np.load(run_dir / "goals.npz") as goals:
            data.goal_records = {k: goals[k] for k in goals.files}
    if (run_dir / "metrics.json").is_file():
        curve = json.loads((run_dir / "metrics.json").read_text()).get("completion_curve") or {}
        data.completion = {"steps": list(curve.get("steps", [])), "ratio": list(curve.get("ratio", []))}
    return data


def uncertainty_points(sigma2: dict, max_points: int = 30_000, seed: int = 0, top_share: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The grid vertices a ray with depth observed (sigma^2 off its initial value), the ``top_share``
    of them with the largest sigma^2, at most ``max_points`` (a seeded subsample).
    sigma2: an ``uncertainty.npz`` dict -> (points (N, 3) float32, sigma^2 (N,) float32)."""
    grid = np.asarray(sigma2["sigma2"], np.float32)
    initial = float(sigma2.get("initial_sigma2", np.nan))
    observed = np.abs(grid - initial) > 1e-4 * max(abs(initial), 1e-6) if np.isfinite(initial) else np.ones(grid.shape, bool)
    index = np.argwhere(observed)
    if top_share < 1.0 and len(index):
        values = grid[tuple(index.T)]
        index = index[values >= np.quantile(values, 1.0 - max(top_share, 0.0))]
    if len(index) > max_points:
        index = index[np.sort(np.random.default_rng(seed).choice(len(index), max_points, replace=False))]
    points = np.asarray(sigma2["origin"], np.float32) + index.astype(np.float32) * np.float32(sigma2["voxel"])
    return points, grid[tuple(index.T)]


def colour_map(values: np.ndarray, name: str = "viridis") -> np.ndarray:
    """Colours of ``values`` (N,) on a log scale between their 2nd and 98th percentiles -> (N, 3) uint8."""
    import matplotlib

    values = np.log(np.maximum(np.asarray(values, np.float64), 1e-12))
    if len(values) == 0:
        return np.zeros((0, 3), np.uint8)
    lo, hi = np.percentile(values, [2, 98])
    scaled = np.clip((values - lo) / max(hi - lo, 1e-9), 0, 1)
    return (matplotlib.colormaps[name](scaled)[:, :3] * 255).astype(np.uint8)


def read_mesh(path):
    """A PLY (with its vertex colours, if any) as a ``trimesh.Trimesh``, unprocessed."""
    import trimesh

    return trimesh.load(Path(path), force="mesh", process=False)
