"""Procedural scenes: determinism, sizes, thin parts, closedness, fair ground truth, colour patterns."""

import functools
import hashlib

import numpy as np
import pytest

from narutojax.config import CameraConfig
from narutojax.scenes import SceneError, load
from narutojax.scenes.layout_space import clearance_to_boxes, sample_free_points
from narutojax.scenes.procedural import PRESETS, make_procedural, make_procedural_with_layout, procedural_layout
from narutojax.sim import Sensor


@functools.lru_cache(maxsize=None)
def built(preset, seed=0):
    return make_procedural_with_layout(preset, seed)


@functools.lru_cache(maxsize=None)
def sensor_of(preset):
    return Sensor(built(preset)[0], CameraConfig(downsample=8, max_depth=1e3))


def digest(scene):
    h = hashlib.sha256()
    for arr in (scene.vertices, scene.faces, scene.vertex_colors, scene.bound):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def unit_normals(tri):
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).astype(np.float64)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def moller_trumbore(origin, dirs, tri):
    """Nearest two-sided hit distance of rays from one origin (3,) along dirs (N, 3) on tri (F, 3, 3); inf on a miss."""
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s = origin[None] - a
    q = np.cross(s, e1)
    out = np.full(len(dirs), np.inf)
    for k, d in enumerate(dirs):
        p = np.cross(d[None], e2)
        det = (p * e1).sum(1)
        ok = np.abs(det) > 1e-12
        inv = 1.0 / np.where(ok, det, 1.0)
        u, v, t = (s * p).sum(1) * inv, (q @ d) * inv, (q * e2).sum(1) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        if hit.any():
            out[k] = t[hit].min()
    return out


def random_dirs(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_unknown_preset_and_bad_seed_raise():
    with pytest.raises(SceneError, match=r"'castle'.*room, office, apartment"):
        make_procedural("castle")
    with pytest.raises(SceneError, match=r"seed must be a non-negative integer"):
        procedural_layout("room", -1)
    with pytest.raises(SceneError, match=r"found only"):
        sample_free_points(procedural_layout("room", 0), 5, seed=0, clearance=3.0)
    assert PRESETS == ("room", "office", "apartment")


def test_same_seed_same_bytes_and_spec_loading():
    first, second = make_procedural("room", 3), make_procedural("room", 3)
    assert digest(first) == digest(second)
    assert first.name == "procedural:room:3"
    assert digest(load("procedural:room:3")) == digest(first)
    assert first.vertices.dtype == np.float32 and first.faces.dtype == np.int32 and first.vertex_colors.dtype == np.float32


@pytest.mark.parametrize("preset", PRESETS)
def test_different_seeds_give_different_layouts(preset):
    a, b = procedural_layout(preset, 0), procedural_layout(preset, 1)
    assert a.box_lo.shape != b.box_lo.shape or not np.array_equal(a.box_lo, b.box_lo)
    assert not np.array_equal(a.interior, b.interior)
    c = procedural_layout(preset, 0)
    assert np.array_equal(a.box_lo, c.box_lo) and np.array_equal(a.box_hi, c.box_hi) and a.objects == c.objects


@pytest.mark.parametrize(
    "preset,size,area", [("room", (7.0, 4.0, 3.0), 28), ("office", (7.0, 6.0, 3.0), 42), ("apartment", (12.0, 8.5, 2.8), 100)]
)
@pytest.mark.slow
def test_extent_bound_and_floor_area(preset, size, area):
    scene, layout = built(preset)
    inside = layout.interior[1] - layout.interior[0]
    np.testing.assert_allclose(inside, size, rtol=0.06)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    np.testing.assert_allclose(np.stack([lo, hi]), layout.interior, atol=1e-5)  # the mesh is the inside of the shell
    np.testing.assert_allclose(scene.bound, np.stack([lo - 0.1, hi + 0.1], axis=1), atol=1e-6)
    rooms = layout.rooms
    floor = np.sum((rooms[:, 1, 0] - rooms[:, 0, 0]) * (rooms[:, 1, 1] - rooms[:, 0, 1]))
    assert 0.85 * area < floor < 1.1 * area
    assert 30_000 < scene.n_faces < 300_000
    if preset == "apartment":
        assert len(rooms) >= 3 and len(layout.doors) >= len(rooms) - 1
        width = np.sort(layout.doors[:, 1, :2] - layout.doors[:, 0, :2], axis=1)[:, 1]
        assert np.all(width >= 0.9 - 1e-9) and np.all(layout.doors[:, 1, 2] >= 2.1 - 1e-9)


@pytest.mark.parametrize("preset", PRESETS)
def test_thin_parts_exist_and_are_meshed(preset):
    scene, layout = built(preset)
    size = layout.box_hi - layout.box_lo
    thin = np.flatnonzero(
        (size[:, :2] >= 0.02 - 1e-9).all(1) & (size[:, :2] <= 0.05 + 1e-9).all(1) & (size[:, 2] >= 0.3) & (layout.box_object >= 0)
    )
    assert len(thin) >= 4
    kinds = {layout.objects[layout.box_object[i]] for i in thin}
    assert kinds & {"dining", "lounge", "desk", "meeting", "floor_lamp", "bistro", "bed"}
    centre = scene.triangles().astype(np.float64).mean(1)
    normal = unit_normals(scene.triangles())
    for i in thin[:8]:  # the -x side of each thin part has faces at mid height
        lo, hi = layout.box_lo[i], layout.box_hi[i]
        on_side = (np.abs(centre[:, 0] - lo[0]) < 1e-5) & (normal[:, 0] < -0.99)
        inside = on_side & (centre[:, 1] > lo[1]) & (centre[:, 1] < hi[1]) & (centre[:, 2] > lo[2]) & (centre[:, 2] < hi[2])
        assert inside.sum() >= 2


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.slow
def test_no_ray_escapes_from_free_points(preset):
    scene, layout = built(preset)
    sensor = sensor_of(preset)
    rng = np.random.default_rng(11)
    for clearance, count in ((0.3, 20), (0.08, 10)):
        starts = sample_free_points(layout, count, seed=5, clearance=clearance)
        origins = np.repeat(starts.astype(np.float64), 500, axis=0)
        dirs = random_dirs(rng, len(origins))
        depth = sensor.cast(origins, dirs, with_color=False).depth
        assert np.all(depth > 0), f"{np.sum(depth <= 0)} of {len(depth)} rays escape"
        assert depth.min() >= clearance - 1e-4  # the free points really are that clear
    tri = scene.triangles().astype(np.float64)
    origin = starts[0].astype(np.float64)
    dirs = random_dirs(rng, 24)
    reference = moller_trumbore(origin, dirs, tri)
    assert np.all(np.isfinite(reference))
    np.testing.assert_allclose(sensor.cast(origin, dirs, with_color=False).depth, reference, atol=1e-4)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.slow
def test_every_face_faces_free_space_and_backs_onto_solid(preset):
    scene, layout = built(preset)
    tri = scene.triangles().astype(np.float64)
    normal = unit_normals(scene.triangles())
    assert np.all(np.abs(normal).max(1) > 1 - 1e-9)  # axis-aligned quads
    centre = tri.mean(1)
    front, back = centre + 1e-3 * normal, centre - 1e-3 * normal
    lo, hi = layout.interior
    assert np.all((front > lo).all(1) & (front < hi).all(1))  # nothing on the outside of the shell
    in_front, behind = np.zeros(len(tri), bool), np.zeros(len(tri), bool)
    order_f, order_b = np.argsort(front[:, 0]), np.argsort(back[:, 0])
    xf, xb = front[order_f, 0], back[order_b, 0]
    for box_lo, box_hi in zip(layout.box_lo, layout.box_hi):  # points within the box's x range only
        f = order_f[np.searchsorted(xf, box_lo[0], "left") : np.searchsorted(xf, box_hi[0], "right")]
        in_front[f] |= np.all((front[f] >= box_lo) & (front[f] <= box_hi), axis=1)
        b = order_b[np.searchsorted(xb, box_lo[0], "right") : np.searchsorted(xb, box_hi[0], "left")]
        behind[b] |= np.all((back[b] > box_lo) & (back[b] < box_hi), axis=1)
    assert not in_front.any(), f"{in_front.sum()} faces look into a solid box"  # seen from free space
    assert behind.all(), f"{(~behind).sum()} faces have free space behind them"  # the other side is solid
    height = hi[2]
    down_at_floor = (normal[:, 2] < -0.5) & (np.abs(centre[:, 2]) < 1e-4)
    up_at_ceiling = (normal[:, 2] > 0.5) & (np.abs(centre[:, 2] - height) < 1e-4)
    assert not down_at_floor.any() and not up_at_ceiling.any()


@pytest.mark.parametrize("preset", PRESETS)
def test_no_slits_between_boxes(preset):
    """Boxes facing each other across a gap leave either no gap or at least 1 cm (no unseeable slits)."""
    layout = procedural_layout(preset, 0)
    lo, hi = layout.box_lo, layout.box_hi
    sep = np.maximum(lo[None] - hi[:, None], lo[:, None] - hi[None])  # (B, B, 3) gap per axis, < 0: overlap
    facing = (sep < -1e-9).sum(-1) == 2
    slit = facing & ((sep > 1e-9) & (sep < 0.01 - 1e-9)).any(-1)
    assert not slit.any(), [(layout.box_role[i], layout.box_role[j]) for i, j in np.argwhere(slit)[:4]]


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.slow
def test_no_coplanar_overlapping_faces(preset):
    tri = built(preset)[0].triangles().astype(np.float64)
    normal = unit_normals(tri.astype(np.float32))
    axis = np.abs(normal).argmax(1)
    rows = np.arange(len(tri))
    plane = np.round(tri[rows, 0, axis] * 1e5).astype(np.int64)
    uv_axes = np.array([[1, 2], [2, 0], [0, 1]])[axis]
    uv = np.take_along_axis(tri, np.broadcast_to(uv_axes[:, None, :], (len(tri), 3, 2)), axis=2)  # (F, 3, 2)
    centroid = uv.mean(1)
    cell = 0.1

    def key(b_u, b_v, rows_):
        return ((axis[rows_] * 2**22 + plane[rows_] + 2**20) * 2**10 + b_u + 8) * 2**10 + b_v + 8

    ckey = key(np.floor(centroid[:, 0] / cell).astype(np.int64), np.floor(centroid[:, 1] / cell).astype(np.int64), rows)
    order = np.argsort(ckey, kind="stable")
    sorted_keys = ckey[order]
    lo_b = np.floor(uv.min(1) / cell).astype(np.int64)
    hi_b = np.floor(uv.max(1) / cell).astype(np.int64)
    pairs_t, pairs_c = [], []
    for du in range(4):
        for dv in range(4):
            sel = (lo_b[:, 0] + du <= hi_b[:, 0]) & (lo_b[:, 1] + dv <= hi_b[:, 1])
            t = rows[sel]
            k = key(lo_b[t, 0] + du, lo_b[t, 1] + dv, t)
            start, end = np.searchsorted(sorted_keys, k, "left"), np.searchsorted(sorted_keys, k, "right")
            count = end - start
            pairs_t.append(np.repeat(t, count))
            pairs_c.append(order[np.repeat(start, count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)])
    t, c = np.concatenate(pairs_t), np.concatenate(pairs_c)
    assert np.all(hi_b - lo_b <= 3)
    t, c = t[t != c], c[t != c]
    a, b, p = uv[t, 0], uv[t, 1], centroid[c]
    e1, e2, r = b - a, uv[t, 2] - a, p - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    s = (r[:, 0] * e2[:, 1] - r[:, 1] * e2[:, 0]) / det
    w = (e1[:, 0] * r[:, 1] - e1[:, 1] * r[:, 0]) / det
    strictly_inside = (s > 1e-6) & (w > 1e-6) & (s + w < 1 - 1e-6)
    assert not strictly_inside.any(), f"{strictly_inside.sum()} face centroids lie inside another coplanar face"
    corners = np.sort(np.round(tri, 6).reshape(len(tri), 3, 3).view([("x", float), ("y", float), ("z", float)])[..., 0], axis=1)
    assert len(np.unique(corners.reshape(len(tri), 3).view("V72"))) == len(tri)  # no duplicate triangles


@pytest.mark.parametrize("preset", PRESETS)
def test_colour_patterns_vary_across_surfaces(preset):
    scene, layout = built(preset)
    tri = scene.triangles()
    normal = unit_normals(tri)
    centre = tri.mean(1)
    colors = scene.vertex_colors[scene.faces]  # (F, 3, 3)
    floor = (normal[:, 2] > 0.99) & (np.abs(centre[:, 2]) < 1e-5)
    wall = np.abs(normal[:, 0]) > 0.99
    assert colors[floor].reshape(-1, 3).std(0).max() > 0.04
    assert colors[wall].reshape(-1, 3).std(0).max() > 0.02
    within = np.abs(colors[floor] - colors[floor].mean(1, keepdims=True)).max()
    assert within > 0.01  # colour also varies inside cells (per-vertex grain)
    assert 0.0 <= scene.vertex_colors.min() and scene.vertex_colors.max() <= 1.0


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.slow
def test_free_points_and_connected_free_space(preset):
    scene, layout = built(preset)
    points = sample_free_points(scene, 50, seed=1)
    assert points.shape == (50, 3) and points.dtype == np.float32
    np.testing.assert_array_equal(points, sample_free_points(layout, 50, seed=1))
    np.testing.assert_array_equal(points, sample_free_points(scene.name, 50, seed=1))
    assert not np.array_equal(points, sample_free_points(layout, 50, seed=2))
    dist = sensor_of(preset).distance_to_surface(points[:10], 0.3)
    assert np.all(dist >= 0.3 - 1e-5)
    # at 1 m height, cells 0.2 m clear of everything form one connected region (rooms joined by doors)
    from scipy import ndimage

    lo, hi = layout.interior
    xs, ys = np.arange(lo[0] + 0.05, hi[0], 0.1), np.arange(lo[1] + 0.05, hi[1], 0.1)
    grid = np.stack(np.meshgrid(xs, ys, [1.0], indexing="ij"), -1).reshape(-1, 3)
    free = (clearance_to_boxes(layout, grid) >= 0.2).reshape(len(xs), len(ys))
    labels, n = ndimage.label(free)
    sizes = np.bincount(labels.ravel())[1:]
    assert free.mean() > 0.35
    assert sizes.max() >= 0.97 * free.sum()
    room_hit = [free[(xs > r[0, 0]) & (xs < r[1, 0])][:, (ys > r[0, 1]) & (ys < r[1, 1])].any() for r in layout.rooms]
    assert all(room_hit)
