"""Real-scan traits of procedural scenes: openings, a tilted or turned frame, vertex noise, random winding.

``procedural:<preset>[:<seed>[:<trait>,<trait>...]]`` builds the closed scene and then applies
its traits, always in the order of ``TRAITS`` (so the order in the spec does not matter):

- ``open_ceiling``: the ceiling and its light panels are removed (rays upward escape);
- ``holes``: 2-4 rectangular holes of 0.3-0.8 m in the outer walls (0.4 m above the floor to
  0.4 m below the ceiling) and one in the floor, centred on visible surface cells;
- ``open_side``: one whole outer wall (a seeded side of the building's box) is removed;
- ``noise``: every vertex moves by a seeded jitter of ``NOISE_STD`` (3 mm) per axis; the jitter
  is a function of the vertex position, so corners shared by neighbouring quads stay together;
- ``tilt``: the whole mesh is expressed in a "first camera" frame: origin at a point 1.5 m above
  the first room's floor centre, rotated by a seeded 10-25 degree tilt about a horizontal axis
  after any yaw (``tilt_transform``);
- ``wall_heavy``, ``sealed_space``: boxes added to the layout before meshing
  (``narutojax.scenes.layout_traits``: tall cabinets along the walls; a sealed strip behind a
  partition wall);
- ``random_winding``: each triangle's winding (and so its normal) flipped with probability 1/2;
- ``yaw``: the whole mesh turned about the vertical through the first room's floor centre by a
  seeded 15-75 degree angle (never a right angle: the walls no longer line up with x and y),
  before any ``tilt``.

New traits are appended to ``TRAITS`` (a trait's random stream follows its position there).

Openings remove whole quads (both triangles of a 5-10 cm cell) by their centres. Each trait draws
from its own stream ``np.random.default_rng([seed, preset index, trait index + 1])``, so adding a
trait never changes the others, and the noise and the tilt use only + - * / and sqrt (no
transcendental functions, no BLAS): the same spec gives the same bytes on every machine.
"""

from __future__ import annotations

import numpy as np

from narutojax.scenes.base import SceneError
from narutojax.scenes.boxmesh import _hash_unit

TRAITS = ("open_ceiling", "holes", "open_side", "noise", "tilt", "wall_heavy", "random_winding", "sealed_space", "yaw")
ALIGNED_TRAITS = ("open_ceiling", "holes", "open_side", "noise", "wall_heavy", "random_winding", "sealed_space")  # the axis-aligned layout still describes the mesh
NOISE_STD = 0.003  # std of the ``noise`` vertex jitter per axis, metres
TILT_RANGE_DEG = (10.0, 25.0)  # range of the ``tilt`` angle about a horizontal axis
# tan of half the tilt range's ends (the rotation is built from a quaternion without trigonometry)
_TAN_HALF_TILT = (0.08748866352592401, 0.22169466264293988)  # tan(5 deg), tan(12.5 deg)
_TAN_HALF_YAW = (0.13165249758739583, 0.7673269879789604)  # tan(7.5 deg), tan(37.5 deg): a 15-75 degree yaw
HOLE_SIZE = (0.3, 0.8)  # side lengths of the ``holes`` rectangles, metres
CAMERA_HEIGHT = 1.5  # height of the ``tilt`` frame's origin above the floor, metres


def parse_traits(text: str, where: str) -> tuple[str, ...]:
    """``"open_ceiling,holes"`` -> the known traits in ``TRAITS`` order (duplicates once).

    Raises SceneError naming ``where``, the unknown trait and the known ones.
    """
    if not text:
        return ()
    names = [t.strip() for t in text.split(",")]
    for name in names:
        if name not in TRAITS:
            raise SceneError(f"{where}: unknown procedural trait {name!r}; known traits: {', '.join(TRAITS)}")
    return tuple(t for t in TRAITS if t in names)


def _rng(seed: int, preset_index: int, trait: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(preset_index), TRAITS.index(trait) + 1])


def _quad_frame(corners: np.ndarray):
    """Per quad (Q, 4, 3): centre (Q, 3), normal axis (Q,) and normal sign (Q,) of an axis-aligned quad."""
    centre = corners.mean(axis=1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    axis = np.abs(normal).argmax(axis=1)
    sign = np.sign(normal[np.arange(len(normal)), axis])
    return centre, axis, sign


def _shell_side(centre, axis, sign, interior, side_axis: int, side_lo: bool) -> np.ndarray:
    """Mask of quads lying on one face of the interior box and facing into it."""
    plane = interior[0 if side_lo else 1, side_axis]
    inward = 1.0 if side_lo else -1.0
    return (axis == side_axis) & (sign == inward) & (np.abs(centre[:, side_axis] - plane) < 1e-6)


def open_ceiling(corners, owner, layout) -> np.ndarray:
    """Quads to drop for ``open_ceiling``: those of the ceiling slab and the light panels. -> (Q,) bool."""
    kinds = np.array(layout.box_kind)
    return np.isin(kinds[owner], ("ceiling", "light"))


def open_side_wall(seed: int, preset_index: int) -> tuple[int, bool]:
    """The outer wall ``open_side`` removes: (axis, at the low end)."""
    side = int(_rng(seed, preset_index, "open_side").integers(0, 4))
    return side % 2, side < 2


def open_side(corners, layout, seed: int, preset_index: int) -> tuple[np.ndarray, tuple[int, bool]]:
    """Quads to drop for ``open_side``: one whole outer wall. -> ((Q,) bool, (axis, at the low end))."""
    side_axis, side_lo = open_side_wall(seed, preset_index)
    centre, axis, sign = _quad_frame(corners)
    return _shell_side(centre, axis, sign, layout.interior, side_axis, side_lo), (side_axis, side_lo)


def holes(corners, layout, seed: int, preset_index: int) -> tuple[np.ndarray, np.ndarray]:
    """Quads to drop for ``holes``: 2-4 rectangles in outer walls and one in the floor.

    Returns ((Q,) bool, (H, 2, 3) the holes' boxes [lo, hi] in layout coordinates, floor hole last).
    """
    rng = _rng(seed, preset_index, "holes")
    centre, axis, sign = _quad_frame(corners)
    interior = layout.interior
    height = interior[1, 2] - interior[0, 2]
    drop = np.zeros(len(corners), bool)
    boxes = []
    walls = [(a, lo) for a in (0, 1) for lo in (True, False)]
    for _ in range(int(rng.integers(2, 5))):
        side_axis, side_lo = walls[int(rng.integers(0, 4))]
        on = _shell_side(centre, axis, sign, interior, side_axis, side_lo)
        on &= (centre[:, 2] > interior[0, 2] + 0.4 + HOLE_SIZE[1] / 2) & (centre[:, 2] < interior[1, 2] - 0.4 - HOLE_SIZE[1] / 2)
        size = rng.uniform(*HOLE_SIZE, size=2)
        if not on.any() or height < 0.8 + 2 * HOLE_SIZE[1]:
            continue
        mid = centre[np.flatnonzero(on)[int(rng.integers(0, int(on.sum())))]]
        half = np.zeros(3)
        half[1 - side_axis], half[2] = size[0] / 2, size[1] / 2
        half[side_axis] = 1e-3
        boxes.append((mid - half, mid + half))
    floor = (axis == 2) & (sign > 0) & (np.abs(centre[:, 2] - interior[0, 2]) < 1e-6)
    size = rng.uniform(*HOLE_SIZE, size=2)
    if floor.any():
        mid = centre[np.flatnonzero(floor)[int(rng.integers(0, int(floor.sum())))]]
        half = np.array([size[0] / 2, size[1] / 2, 1e-3])
        boxes.append((mid - half, mid + half))
    for lo, hi in boxes:
        drop |= np.all((centre > lo) & (centre < hi), axis=1)
    return drop, np.array(boxes, np.float64).reshape(-1, 2, 3)


def noise_offsets(points: np.ndarray, seed: int, preset_index: int) -> np.ndarray:
    """Seeded jitter (N, 3) float64 of std ``NOISE_STD`` per axis at points (N, 3) on the 0.1 mm grid.

    Each component is an Irwin-Hall sum of 4 hashed uniforms (variance 1/3, scaled), keyed on the
    point's integer 0.1 mm coordinates, so equal points get equal offsets.
    """
    key = np.round(np.asarray(points, np.float64) * 1e4).astype(np.int64)
    base = (int(seed) * 7919 + int(preset_index) * 104729 + 1000003 * (TRAITS.index("noise") + 1)) & 0x7FFFFFFF
    out = np.empty(key.shape, np.float64)
    for k in range(3):
        total = np.zeros(len(key))
        for j in range(4):
            total += _hash_unit(key[:, 0], key[:, 1], key[:, 2], base + 8 * k + j)
        out[:, k] = (total - 2.0) * (NOISE_STD * 3.0**0.5)
    return out


def _unit2(rng) -> tuple[float, float]:
    """A uniformly random unit 2-vector by rejection in the unit disc (no trigonometry)."""
    while True:
        x, y = (float(v) for v in rng.uniform(-1.0, 1.0, size=2))
        r2 = x * x + y * y
        if 1e-6 < r2 <= 1.0:
            r = r2**0.5
            return x / r, y / r


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _quat_matrix(q) -> np.ndarray:
    w, x, y, z = q
    n = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def tilt_transform(layout, seed: int, preset_index: int) -> np.ndarray:
    """The ``tilt`` trait's (4, 4) float64 map from layout coordinates to the tilted mesh's frame.

    x_tilted = R (x - origin): origin 1.5 m above the first room's floor centre; R = a tilt of
    10-25 degrees about a seeded horizontal axis after a seeded yaw about z (so the tilted
    frame's up, R e_z, is 10-25 degrees from its +z).
    """
    rng = _rng(seed, preset_index, "tilt")
    t = float(rng.uniform(*_TAN_HALF_TILT))  # tan(angle / 2)
    hx, hy = _unit2(rng)  # horizontal tilt axis
    c, s = _unit2(rng)  # (cos, sin) of half the yaw
    q = _quat_mul((1.0, t * hx, t * hy, 0.0), (c, 0.0, 0.0, s))
    rot = _quat_matrix(q)
    room = layout.rooms[0]
    origin = np.array([(room[0, 0] + room[1, 0]) / 2, (room[0, 1] + room[1, 1]) / 2, room[0, 2] + CAMERA_HEIGHT])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -(rot * origin[None, :]).sum(axis=1)
    return out


def transform_exact(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Points (N, 3) mapped by a (4, 4) transform with element-wise products and sums only
    (no BLAS, whose summation order may differ between machines). -> (N, 3) float64."""
    points = np.asarray(points, np.float64)
    out = np.empty_like(points)
    for i in range(3):
        out[:, i] = points[:, 0] * transform[i, 0] + points[:, 1] * transform[i, 1] + points[:, 2] * transform[i, 2] + transform[i, 3]
    return out


def yaw_transform(layout, seed: int, preset_index: int) -> np.ndarray:
    """The ``yaw`` trait's (4, 4) float64 map: a seeded 15-75 degree turn about the vertical through
    the first room's floor centre (built from a quaternion without trigonometry, as ``tilt``)."""
    rng = _rng(seed, preset_index, "yaw")
    t = float(rng.uniform(*_TAN_HALF_YAW)) * (1.0 if rng.uniform() < 0.5 else -1.0)  # tan(angle / 2)
    c = 1.0 / (1.0 + t * t) ** 0.5
    rot = _quat_matrix((c, 0.0, 0.0, t * c))
    room = layout.rooms[0]
    centre = np.array([(room[0, 0] + room[1, 0]) / 2, (room[0, 1] + room[1, 1]) / 2, room[0, 2]])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = centre - (rot * centre[None, :]).sum(axis=1)
    return out


def random_winding(faces: np.ndarray, seed: int, preset_index: int) -> np.ndarray:
    """The ``random_winding`` trait: faces (F, 3) with each triangle's last two corners swapped with
    probability 1/2 (its normal flipped). -> (F, 3)."""
    flip = _rng(seed, preset_index, "random_winding").random(len(faces)) < 0.5
    out = np.array(faces, copy=True)
    out[flip] = out[flip][:, [0, 2, 1]]
    return out
