"""The space a run's rays observed, and the mesh of only that (``mapping.mesh_observed_only``).

SPEC section 8: "unknown" space is observation count 0. A surface is observed where a ray returned
from it. Here, on the host, every frame of a run is cast again through the run's frame source (the
simulator, or a recorded sequence's own depth images): every ``SURFACE_STRIDE``-th pixel (both ways)
marks the voxel (``VOXEL``) its return falls in (``SurfaceMarks``), and the marks grown by ``band``
(the SDF truncation) are the observed surface space. The extracted mesh keeps the faces whose
centroid lies in it; the rest is surface the map made up where no ray returned: in space no ray
reached (a sealed space, the bound's corners outside a scan's walls, the back of a wall) and in
space rays crossed without a return (an extrapolated wall across an opening, a floater). The count
of 20 cm cells holding a mark is the run's observed surface area, which ``loop.stop_when_done``
watches (``narutojax.stop_rule``): like a completion ratio, it does not grow when a known surface is
seen again.

``phantom_area_share``: the share of a mesh's area farther than ``PHANTOM_DISTANCE`` from the GT
surface (face centroids, area-weighted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage

from narutojax import geometry

VOXEL = 0.05  # metres: the observed-space grid
SURFACE_STRIDE = 3  # every this many pixels (both ways) marks the voxel of its return
COUNT_CELL = 4  # voxels a side of the cells that count observed surface (20 cm)
PHANTOM_DISTANCE = 0.3  # metres from the GT surface beyond which a mesh's area is phantom


@dataclass(frozen=True)
class ObservedSpace:
    """A boolean voxel grid: mask (nx, ny, nz), voxel (i, j, k) spans origin + [i, i + 1) * voxel."""

    mask: np.ndarray
    origin: np.ndarray
    voxel: float

    def contains(self, points) -> np.ndarray:
        """Whether each point (N, 3) lies in an observed voxel (outside the grid: no). -> (N,) bool."""
        index = np.floor((np.asarray(points, np.float64) - self.origin) / self.voxel).astype(np.int64)
        inside = np.all((index >= 0) & (index < np.array(self.mask.shape)), axis=1)
        out = np.zeros(len(index), bool)
        out[inside] = self.mask[tuple(index[inside].T)]
        return out

    @property
    def share(self) -> float:
        """Share of the grid's voxels observed."""
        return float(self.mask.mean())


class SurfaceMarks:
    """The voxels (``VOXEL``) that held a return of the run's frames so far, marked frame by frame on
    the host (the runner after each chunk; ``observed_space`` at once).

    bound: (3, 2) the grid's extent; band: metres around a marked voxel that count as observed surface
    (the SDF truncation: the map's surface lies within it of a return)."""

    def __init__(self, bound, band: float, voxel: float = VOXEL):
        bound = np.asarray(bound, np.float64)
        self.origin = bound[:, 0]
        self.voxel = float(voxel)
        self.band = float(band)
        self.mask = np.zeros(tuple(int(n) for n in np.maximum(np.ceil((bound[:, 1] - bound[:, 0]) / voxel), 1)), bool)

    def mark(self, source, camera, poses, sensor_poses=None, first_frame: int = 0, miss_depth: float = -1.0) -> "SurfaceMarks":
        """Mark the returns of the frames at ``poses`` (T, 4, 4), the map's poses of frames
        first_frame .. first_frame + T - 1 (the rays are laid out from these).

        source: a frame source, ``pixels(t, c2w, pixel_index, noise_seed=, miss_depth=) -> (rgb, depth)``
        (``passive.SensorFrames``, ``sequences.SequenceSimulator.frames``); camera: the run's CameraConfig;
        sensor_poses: (T, 4, 4) where the camera truly was (the frames are rendered there; None:
        ``poses``; a recorded sequence returns its own frame t whatever the pose). A depth <= 0 (a
        miss, ``miss_depth``, or an invalid pixel) marks nothing. -> self."""
        width, height = camera.image_width, camera.image_height
        pixels = (np.arange(0, height, SURFACE_STRIDE)[:, None] * width + np.arange(0, width, SURFACE_STRIDE)[None, :]).ravel()
        directions = np.asarray(geometry.pixel_directions(geometry.image_pixels(width, height), camera.intrinsics), np.float64)[pixels]
        poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
        sensor_poses = poses if sensor_poses is None else np.asarray(sensor_poses, np.float64).reshape(-1, 4, 4)
        shape = np.array(self.mask.shape)
        for offset, (c2w, true_c2w) in enumerate(zip(poses, sensor_poses)):
            t = first_frame + offset
            _, depth = source.pixels(t, true_c2w, pixels, noise_seed=t, miss_depth=miss_depth)
            depth = np.asarray(depth, np.float64)
            hit = depth > 0
            points = c2w[:3, 3] + (directions[hit] * depth[hit, None]) @ c2w[:3, :3].T  # z-depth along a z = 1 direction
            index = np.floor((points - self.origin) / self.voxel).astype(np.int64)
            inside = np.all((index >= 0) & (index < shape), axis=1)
            self.mask[tuple(index[inside].T)] = True
        return self

    @property
    def count(self) -> int:
        """Cells of ``COUNT_CELL`` x ``COUNT_CELL`` x ``COUNT_CELL`` voxels holding a mark so far: the
        observed surface area in cells (the progress ``loop.stop_when_done`` watches). Cells, not
        voxels: a frame's returns lie farther apart than a voxel at range, so a voxel count grows with
        every new view of a known surface; a cell holds many returns of any view that sees it."""
        n = COUNT_CELL
        padded = np.pad(self.mask, [(0, -size % n) for size in self.mask.shape])
        cells = padded.reshape(padded.shape[0] // n, n, padded.shape[1] // n, n, padded.shape[2] // n, n)
        return int(cells.any(axis=(1, 3, 5)).sum())

    def space(self) -> "ObservedSpace":
        """The observed surface space: the marks grown by ``band`` (a cube of ceil(band / voxel) voxels)."""
        reach = int(np.ceil(self.band / self.voxel - 1e-9))
        grown = ndimage.binary_dilation(self.mask, structure=np.ones((3, 3, 3), bool), iterations=reach) if reach > 0 else self.mask.copy()
        return ObservedSpace(grown, self.origin, self.voxel)


def observed_space(source, camera, poses, bound, band: float, miss_depth: float = -1.0, voxel: float = VOXEL, sensor_poses=None) -> ObservedSpace:
    """The observed surface space of a run's frames at ``poses`` (T, 4, 4) at once: ``SurfaceMarks``
    (bound, band, voxel) marked with every frame (arguments as ``SurfaceMarks.mark``). -> ObservedSpace."""
    return SurfaceMarks(bound, band, voxel).mark(source, camera, poses, sensor_poses, miss_depth=miss_depth).space()


def face_areas(mesh: trimesh.Trimesh) -> np.ndarray:
    """Area (F,) of each face of a mesh (0 for an empty mesh)."""
    return np.asarray(mesh.area_faces, np.float64) if len(mesh.faces) else np.zeros(0)


def observed_only(mesh: trimesh.Trimesh, observed: ObservedSpace) -> tuple[trimesh.Trimesh, float]:
    """The faces of ``mesh`` whose centroid lies in observed space (vertex colours kept), and the share
    of its area left out (``unobserved_surface_share``; 0 for an empty mesh). -> (mesh, share)."""
    if len(mesh.faces) == 0:
        return mesh, 0.0
    keep = observed.contains(mesh.triangles_center)
    areas = face_areas(mesh)
    share = float(areas[~keep].sum() / max(areas.sum(), 1e-12))
    kept = mesh.submesh([np.flatnonzero(keep)], append=True, repair=False) if keep.any() else trimesh.Trimesh()
    return kept, share


def phantom_area_share(mesh: trimesh.Trimesh, gt_distance) -> float:
    """Share of ``mesh``'s area whose face centroids lie farther than ``PHANTOM_DISTANCE`` from the GT.

    gt_distance: points (N, 3) -> unsigned distance (N,) to the GT surface (``gt_sdf.MeshDistance.distance``).
    -> float in [0, 1] (0 for an empty mesh)."""
    if len(mesh.faces) == 0:
        return 0.0
    areas = face_areas(mesh)
    far = np.asarray(gt_distance(mesh.triangles_center)) > PHANTOM_DISTANCE
    return float(areas[far].sum() / max(areas.sum(), 1e-12))


def observed_mesh(mesh: trimesh.Trimesh, space: ObservedSpace, observed_only_on: bool = True, scene=None) -> tuple[trimesh.Trimesh, dict]:
    """A run's output mesh: ``mesh`` (the whole extraction) less its faces outside ``space`` when
    ``observed_only_on`` (``mapping.mesh_observed_only``), with the metrics of that.

    scene: the GT Scene, or None (no ``phantom_area_share``).
    -> (mesh, {"unobserved_surface_share", "mesh_observed_only"[, "phantom_area_share"]})."""
    kept, share = observed_only(mesh, space)
    out = kept if observed_only_on else mesh
    metrics = {"unobserved_surface_share": share, "mesh_observed_only": bool(observed_only_on)}
    if scene is not None:
        from narutojax.ground_truth.distance import MeshDistance

        metrics["phantom_area_share"] = phantom_area_share(out, MeshDistance(scene.vertices, scene.faces).distance)
    return out, metrics
