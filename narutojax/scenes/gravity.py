"""Gravity from a mesh without trusting its face winding (``scene.up_axis=auto``).

Real scans carry unreliable normal signs, so nothing here reads which way a face points, only
which way its plane lies and where the geometry is:

1. Axes: the area-weighted face normals, folded onto a hemisphere, are clustered (a cube-map
   histogram seeds an axial mean shift: a normal and its negation count alike). Each axis gives
   two candidate ups, +a and -a.
2. For a candidate up u, the floor is the largest plane perpendicular to u near the bottom of the
   mesh along u (a 2 cm height histogram of the faces whose plane is within ``PLANE_DEG`` of
   perpendicular to u, then a plane refit of its faces, which also refines u), the top the same at
   the other end.
3. Evidence, in m^2: ``support`` is the area of surfaces parallel to that floor standing within
   ``SLAB`` (1 m) above it (seats, tabletops, beds, the tops of low furniture) minus the same
   within 1 m below the top, and ``clutter`` the area of all geometry in those two slabs, low minus
   high. Furniture stands on the floor with open space above it; the walls span floor to ceiling
   and cancel; seen from a wall instead, the furniture against it and against the opposite wall
   cancel, and a floor or ceiling is no nearer one end than the other. Both change sign with u:
   score(u) = support + ``CLUTTER_WEIGHT`` clutter = -score(-u) (but for the shell below), so the
   sign comes from the geometry. Planes parallel to the floor that hold ``BIG_PLANE_SHARE`` of its area (a partition
   wall seen from the wall beside it, a sealed space's sides) are shell and left out of both. A
   candidate whose bottom plane holds less than ``MIN_FLOOR_SHARE`` of the largest end plane of any
   candidate (the ceiling side of a scan without a ceiling, an open side) has no floor and does
   not count.
4. The input's own up comes first: when the input's +z lies within ``ALIGNED_DEG`` of a
   candidate, that candidate is kept unless another scores ``PRIOR_MARGIN`` times as much (or it
   scores <= 0: furniture would hang from it). Otherwise the best candidate wins
   when it scores ``AMBIGUITY`` times the best candidate more than 30 degrees from it; closer
   calls are refused, naming both (``scene.up_axis=x|y|z``, or ``scene.rotation``, decides).

``wall_yaw`` then finds the turn about the vertical that lines the walls up with x and y (the
area-weighted circular mean of 4 theta over the vertical faces' normal angles). All host numpy,
float64; meshes over ``MAX_FACES`` faces are thinned to every k-th face.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from narutojax.scenes.base import SceneError

PLANE_DEG = 20.0  # a face lies in a plane perpendicular to u when its normal is within this angle of +-u
SLAB = 1.0  # metres above the floor (and below the top) where the support and clutter are counted
SLAB_GAP = 0.05  # the slabs start this far from the floor / top plane (the planes themselves are left out)
CLUTTER_WEIGHT = 0.25  # weight of the all-orientation clutter beside the parallel support
ALIGNED_DEG = 3.0  # the input's +z within this angle of a candidate up is "already aligned"
PRIOR_MARGIN = 1.5  # an aligned input +z is kept unless another candidate scores this many times as much
AMBIGUITY = 1.25  # without an aligned input axis, the best must score this many times the runner-up
MIN_FLOOR_SHARE = 0.25  # a floor plane holds at least this share of the largest end plane of any candidate (else: an opening, a scan without a ceiling)
BIG_PLANE_SHARE = 0.4  # a plane parallel to the floor holding this share of its area is shell (a partition), not furniture
VERTICAL_DEG = 10.0  # wall_yaw: faces whose normal is within this angle of horizontal are walls
MAX_FACES = 100_000
_SEED_BINS = 16
_MAX_AXES = 8


@dataclass(frozen=True)
class Candidate:
    """One candidate up u of ``estimate_up``: u (3,) unit in the input frame, the floor plane's
    offset along u and area, the top plane's offset and area, the evidence (m^2) and the score."""

    up: np.ndarray
    floor_height: float
    floor_area: float
    top_height: float
    top_area: float
    support: float
    clutter: float
    has_floor: bool = True

    @property
    def score(self) -> float:
        """support + CLUTTER_WEIGHT clutter (m^2); a candidate without a floor plane scores -inf."""
        return self.support + CLUTTER_WEIGHT * self.clutter if self.has_floor and self.floor_area > 0 else -np.inf

    def describe(self) -> str:
        """One phrase: the direction, its score and its evidence."""
        up = np.round(self.up, 3).tolist()
        return (
            f"up {up} (score {self.score:.2f} m^2: support {self.support:.2f}, clutter {self.clutter:.2f}; "
            f"floor {self.floor_area:.1f} m^2, top {self.top_area:.1f} m^2, {self.top_height - self.floor_height:.2f} m apart)"
        )


@dataclass(frozen=True)
class GravityEstimate:
    """Result of ``estimate_up`` in the input mesh's frame.

    up: (3,) unit vector, the floor's normal pointing into the room; floor_height / floor_area: the
    floor plane's offset along ``up`` (input units) and area; score and runner_up: the chosen
    candidate's score and the best score of a candidate more than 30 degrees away (-inf: none);
    chosen / second: those candidates; candidates: every candidate considered; reason: why the
    chosen one won (``input +z`` or ``best score``); directions (K, 3) / scores (K,):
    the candidates' ups and scores.
    """

    chosen: Candidate
    second: Candidate | None
    candidates: tuple
    reason: str

    @property
    def up(self) -> np.ndarray:
        return self.chosen.up

    @property
    def floor_height(self) -> float:
        return self.chosen.floor_height

    @property
    def floor_area(self) -> float:
        return self.chosen.floor_area

    @property
    def score(self) -> float:
        return self.chosen.score

    @property
    def runner_up(self) -> float:
        return self.second.score if self.second is not None else -np.inf

    @property
    def directions(self) -> np.ndarray:
        return np.array([c.up for c in self.candidates])

    @property
    def scores(self) -> np.ndarray:
        return np.array([c.score for c in self.candidates])

    @property
    def tilt_deg(self) -> float:
        """Angle between the input's +z and the estimated up, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.up[2], -1.0, 1.0))))

    def describe(self) -> str:
        """Two lines for ``narutojax scene``: the chosen up and the runner-up, with their evidence."""
        second = self.second.describe() if self.second is not None else "none"
        return f"gravity: chosen {self.chosen.describe()} [{self.reason}]\ngravity: runner-up {second}"


def face_data(vertices, faces):
    """Triangles (F, 3, 3), unit normals (F, 3) (sign as wound) and areas (F,) of the
    non-degenerate faces, float64; meshes over ``MAX_FACES`` faces thinned (areas scaled)."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces)
    stride = int(np.ceil(len(faces) / MAX_FACES)) if len(faces) > MAX_FACES else 1
    tri = vertices[faces[::stride]]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    ok = norm > 1e-12
    return tri[ok], cross[ok] / norm[ok, None], 0.5 * stride * norm[ok]


def _fold(normals) -> np.ndarray:
    """Normals (F, 3) with the sign that makes their largest component positive."""
    major = np.abs(normals).argmax(axis=1)
    return normals * np.sign(normals[np.arange(len(normals)), major])[:, None]


def _axial_mean_shift(d, normals, areas) -> np.ndarray:
    """Refine an axis (3,) to the area-weighted axial mean of the normals within 15, then 5 degrees."""
    for window, steps in ((15.0, 4), (5.0, 4)):
        for _ in range(steps):
            dots = normals @ d
            near = np.abs(dots) > np.cos(np.radians(window))
            if not near.any():
                return d
            mean = (areas[near, None] * normals[near] * np.sign(dots[near])[:, None]).sum(axis=0)
            norm = np.linalg.norm(mean)
            if norm < 1e-12:
                return d
            d = mean / norm
    return d


def plane_axes(normals, areas, min_share: float = 0.01) -> np.ndarray:
    """The dominant plane orientations of a mesh, sign-free: (K, 3) unit axes (K <= 8), heaviest first,
    each holding at least ``min_share`` of the area within 10 degrees and 10 degrees from the others."""
    folded = _fold(normals)
    major = np.abs(folded).argmax(axis=1)
    rows = np.arange(len(folded))
    u = folded[rows, (major + 1) % 3] / folded[rows, major]
    v = folded[rows, (major + 2) % 3] / folded[rows, major]
    iu = np.clip(((u + 1) * 0.5 * _SEED_BINS).astype(np.int64), 0, _SEED_BINS - 1)
    iv = np.clip(((v + 1) * 0.5 * _SEED_BINS).astype(np.int64), 0, _SEED_BINS - 1)
    cell = (major * _SEED_BINS + iu) * _SEED_BINS + iv
    weight = np.bincount(cell, weights=areas, minlength=3 * _SEED_BINS**2)
    total, cos10 = float(areas.sum()), np.cos(np.radians(10.0))
    axes: list[np.ndarray] = []
    for c in np.argsort(-weight, kind="stable")[:4 * _MAX_AXES]:
        if weight[c] <= 0 or len(axes) >= _MAX_AXES:
            break
        members = cell == c
        seed = (areas[members, None] * folded[members]).sum(axis=0)
        d = _axial_mean_shift(seed / np.linalg.norm(seed), normals, areas)
        share = areas[np.abs(normals @ d) > cos10].sum() / total
        if share >= min_share and all(abs(d @ e) < cos10 for e in axes):
            axes.append(d)
    return np.array(axes).reshape(-1, 3)


def _weighted_quantile(values, weights, q: float) -> float:
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    return float(values[order][min(np.searchsorted(cum, q * cum[-1]), len(order) - 1)])


def _end_plane(u, tri, normals, areas, window: float = 0.15, bin_size: float = 0.02):
    """The largest plane perpendicular to u near the bottom of the mesh along u, sign-free.

    -> (u refined by a plane fit of its faces (3,), its offset along u, its area (faces within 3 cm)),
    or None when no face lies in such a plane there."""
    centres = tri.mean(axis=1)
    in_plane = np.abs(normals @ u) > np.cos(np.radians(PLANE_DEG))
    height = centres @ u
    lo = _weighted_quantile(height, areas, 0.002)
    near = in_plane & (height < lo + window)
    if areas[near].sum() <= 0:
        return None
    hist = np.bincount(np.floor((height[near] - lo) / bin_size).astype(np.int64).clip(0), weights=areas[near])
    level, band = lo + (int(hist.argmax()) + 0.5) * bin_size, 0.03
    for _ in range(3):  # fit the plane to its faces, then refit to those close to it
        plane = in_plane & (np.abs(height - level) < band)
        weight = areas[plane]
        if weight.sum() <= 1e-9:  # a degenerate plane (no area): keep the last estimate
            break
        centre = (weight[:, None] * centres[plane]).sum(axis=0) / weight.sum()
        offset = centres[plane] - centre
        evals, evecs = np.linalg.eigh((weight[:, None, None] * offset[:, :, None] * offset[:, None, :]).sum(axis=0))
        if evals[1] > 1e-4 * max(evals[2], 1e-12):  # spans two directions: a plane, not a strip
            fitted = evecs[:, 0] * np.sign(evecs[:, 0] @ u)
            if fitted @ u > np.cos(np.radians(5.0)):
                u = fitted
        height = centres @ u
        level, band = float(centre @ u), 0.01
    plane = in_plane & (np.abs(height - level) < 0.03)
    return u, level, float(areas[plane].sum())


def evaluate(u, tri, normals, areas) -> Candidate:
    """The evidence for up = u (3,): see the module docstring, steps 2-3. -> Candidate."""
    u = np.asarray(u, np.float64) / np.linalg.norm(u)
    bottom, top = _end_plane(u, tri, normals, areas), _end_plane(-u, tri, normals, areas)
    if bottom is not None:
        u = bottom[0]
    height = tri.mean(axis=1) @ u
    floor_height, floor_area = (bottom[1], bottom[2]) if bottom is not None else (float(height.min()), 0.0)
    top_height, top_area = (-top[1], top[2]) if top is not None else (float(height.max()), 0.0)
    parallel = np.abs(normals @ u) > np.cos(np.radians(PLANE_DEG))
    low = (height > floor_height + SLAB_GAP) & (height < floor_height + SLAB)
    high = (height < top_height - SLAB_GAP) & (height > top_height - SLAB)
    shell = parallel & _inner_planes(height, parallel, areas, BIG_PLANE_SHARE * floor_area)
    low, high = low & ~shell, high & ~shell
    support = float(areas[parallel & low].sum() - areas[parallel & high].sum())
    clutter = float(areas[low].sum() - areas[high].sum())
    return Candidate(u, float(floor_height), float(floor_area), float(top_height), float(top_area), support, clutter)


def _inner_planes(height, parallel, areas, min_area: float, bin_size: float = 0.02) -> np.ndarray:
    """Faces (F,) bool of the planes parallel to the floor that hold at least ``min_area`` (a 3-bin
    window of a ``bin_size`` height histogram): partitions, mezzanines, a sealed space's walls; shell
    to leave out of the evidence, not furniture."""
    if min_area <= 0 or not parallel.any():
        return np.zeros(len(height), bool)
    lo = float(height[parallel].min())
    index = np.floor((height - lo) / bin_size).astype(np.int64).clip(0)
    hist = np.bincount(index[parallel], weights=areas[parallel])
    window = hist + np.concatenate([[0.0], hist[:-1]]) + np.concatenate([hist[1:], [0.0]])
    big = np.zeros(len(hist) + 1, bool)
    big[:-1] = window >= min_area
    return big[np.minimum(index, len(hist))]


def _ambiguous(where: str, best: Candidate, second: Candidate) -> SceneError:
    return SceneError(
        f"{where}: ambiguous gravity: {best.describe()} or {second.describe()}; "
        "set scene.up_axis=x|y|z (the input axis that points up), or scene.rotation, to decide"
    )


def estimate_up(vertices, faces, where: str = "scene.up_axis=auto") -> GravityEstimate:
    """Gravity from the mesh: the up direction (floor normal) in the mesh's own frame, whatever its
    face winding. vertices: (V, 3), faces: (F, 3). See the module docstring. -> GravityEstimate;
    SceneError naming ``where`` when no floor is found or two candidates are too close to call."""
    tri, normals, areas = face_data(vertices, faces)
    if len(areas) == 0:
        raise SceneError(f"{where}: the mesh has no non-degenerate faces to estimate gravity from")
    candidates = tuple(evaluate(s * a, tri, normals, areas) for a in plane_axes(normals, areas) for s in (1.0, -1.0))
    largest = max((max(c.floor_area, c.top_area) for c in candidates), default=0.0)
    candidates = tuple(dataclasses.replace(c, has_floor=c.floor_area >= MIN_FLOOR_SHARE * largest) for c in candidates)
    if not candidates or max(c.score for c in candidates) <= 0:
        raise SceneError(f"{where}: found no floor (no plane at the bottom of the mesh with more surface standing above it than hanging below the top)")
    by_score = sorted(candidates, key=lambda c: -c.score)
    best = by_score[0]
    aligned = [c for c in candidates if c.up[2] > np.cos(np.radians(ALIGNED_DEG))]
    prior = aligned[0] if aligned else None
    if prior is not None and prior.score > 0 and best.score <= PRIOR_MARGIN * prior.score:
        chosen, reason = prior, "input +z"
    else:
        chosen, reason = best, "best score"
    far = [c for c in by_score if c.up @ chosen.up < np.cos(np.radians(30.0))]
    second = far[0] if far else None
    if reason == "best score" and second is not None and second.score > 0 and chosen.score < AMBIGUITY * second.score:
        raise _ambiguous(where, chosen, second)
    return GravityEstimate(chosen, second, candidates, reason)


def up_rotation(up) -> np.ndarray:
    """The smallest rotation taking the unit vector ``up`` (3,) to +z -> (3, 3) float64; a flip
    (up within 1e-9 of -z) turns half a turn about the input's x axis."""
    a = np.asarray(up, np.float64) / np.linalg.norm(up)
    v, c = np.cross(a, [0.0, 0.0, 1.0]), float(a[2])
    if c < -1.0 + 1e-9:
        return np.diag([1.0, -1.0, -1.0])
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def wall_yaw(vertices, faces) -> float:
    """The turn about +z (radians, in (-pi/4, pi/4]) that lines the walls of a z-up mesh up with x and
    y: minus the area-weighted circular mean of 4 theta over the normals of its vertical faces,
    divided by 4 (0 when it has none)."""
    _, normals, areas = face_data(vertices, faces)
    vertical = np.abs(normals[:, 2]) < np.sin(np.radians(VERTICAL_DEG))
    if not vertical.any():
        return 0.0
    theta = np.arctan2(normals[vertical, 1], normals[vertical, 0])
    weights = areas[vertical] * np.hypot(normals[vertical, 0], normals[vertical, 1])
    mean = np.sum(weights * np.exp(4j * theta))
    if abs(mean) < 1e-9 * max(weights.sum(), 1e-12):
        return 0.0
    yaw = -np.angle(mean) / 4.0
    return float(yaw - np.pi / 2 if yaw > np.pi / 4 else yaw)


def yaw_matrix(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about +z -> (3, 3) float64."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
