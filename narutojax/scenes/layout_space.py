"""Free-space queries on a procedural scene's layout (its boxes), for start poses and tests: the
layout-to-world transform, the layout while it still describes the mesh, the distance to the
nearest box, and seeded free points clear of all geometry."""

from __future__ import annotations

import numpy as np

from narutojax.scenes import traits as tr
from narutojax.scenes.base import Scene, SceneError
from narutojax.scenes.procedural import PRESETS, ProceduralLayout, parse_spec, procedural_layout, traited_layout


def layout_frame(source) -> np.ndarray:
    """The (4, 4) map from a procedural scene's layout coordinates to its world frame.

    source: a procedural Scene or spec / name string; the ``yaw`` and ``tilt`` traits' transforms, then the
    scene's ``to_world`` (identity for a string). -> (4, 4) float64.
    """
    name = source.name if isinstance(source, Scene) else str(source)
    preset, seed, traits = parse_spec(name)
    out = np.eye(4)
    if "yaw" in traits:
        out = tr.yaw_transform(procedural_layout(preset, seed), seed, PRESETS.index(preset))
    if "tilt" in traits:
        out = tr.tilt_transform(procedural_layout(preset, seed), seed, PRESETS.index(preset)) @ out
    if isinstance(source, Scene):
        out = np.asarray(source.to_world, np.float64) @ out
    return out


def layout_of(source) -> ProceduralLayout | None:
    """The layout of a procedural scene while it describes the mesh in its world frame, else None.

    source: a ProceduralLayout (returned as is), a procedural Scene, or a spec / name string.
    None after the ``tilt`` trait or a non-identity ``to_world`` (``scene.up_axis`` / ``scene.rotation``):
    the boxes are then not where the mesh is, and free points come from the mesh instead
    (``narutojax.sim.free_space.sample_free_points``). Raises SceneError for other names.
    """
    if isinstance(source, ProceduralLayout):
        return source
    if not isinstance(source, (Scene, str)):
        raise SceneError(f"expected a ProceduralLayout, a procedural Scene or a spec string, got {type(source).__name__}")
    name = source.name if isinstance(source, Scene) else source
    if not name.startswith("procedural:"):
        raise SceneError(f"no procedural layout for {name!r}: not a procedural scene")
    preset, seed, traits = parse_spec(name)
    if not set(traits) <= set(tr.ALIGNED_TRAITS):
        return None
    if isinstance(source, Scene) and not np.array_equal(np.asarray(source.to_world), np.eye(4)):
        return None
    return traited_layout(preset, seed, traits)


def _layout_of(source) -> ProceduralLayout:
    """``layout_of`` for the free-point sampler: a SceneError (naming the fallback) instead of None."""
    layout = layout_of(source)
    if layout is None:
        raise SceneError(
            f"{source.name if isinstance(source, Scene) else source}: the procedural layout does not describe this mesh "
            "(tilt trait, or a scene.up_axis / scene.rotation transform); sample free points from the mesh with "
            "narutojax.sim.free_space.sample_free_points(Sensor(scene, camera), n, seed)"
        )
    return layout


def clearance_to_boxes(layout: ProceduralLayout, points: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest solid box (0 inside one). points: (N, 3) -> (N,) float64."""
    points = np.asarray(points, np.float64)
    out = np.empty(len(points))
    for start in range(0, len(points), 256):
        p = points[start : start + 256, None, :]
        gap = np.maximum(np.maximum(layout.box_lo[None] - p, p - layout.box_hi[None]), 0.0)
        out[start : start + 256] = np.sqrt((gap * gap).sum(axis=2)).min(axis=1)
    return out


def sample_free_points(source, n: int, seed: int = 0, clearance: float = 0.3) -> np.ndarray:
    """Uniform random points inside the building at least ``clearance`` metres from all geometry.

    source: a ProceduralLayout, a procedural Scene, or a spec string "procedural:<preset>[:<seed>[:<traits>]]";
    n: number of points; seed: sampling seed. Returns (n, 3) float32 in the layout's frame. Raises
    SceneError when free space that clear cannot be found, and when the layout does not describe
    the scene's mesh (``layout_of`` is None: the ``tilt`` trait, a rotated world frame). With the
    ``noise`` trait the points are within 1.2 cm (4 std) of the stated clearance; with openings
    they may lie near an opening (clear of geometry, but not enclosed).
    """
    layout = _layout_of(source)
    if n < 0 or clearance < 0:
        raise SceneError(f"sample_free_points: n ({n}) and clearance ({clearance}) must be >= 0")
    rng = np.random.default_rng([int(seed), 7])
    found, total = [], 0
    for _ in range(200):
        if total >= n:
            break
        cand = rng.uniform(layout.interior[0], layout.interior[1], size=(max(4 * (n - total), 64), 3))
        ok = cand[clearance_to_boxes(layout, cand) >= clearance]
        found.append(ok)
        total += len(ok)
    if total < n:
        raise SceneError(
            f"procedural:{layout.preset}:{layout.seed}: found only {total} of {n} points {clearance} m from all geometry"
        )
    return np.concatenate(found)[:n].astype(np.float32)
