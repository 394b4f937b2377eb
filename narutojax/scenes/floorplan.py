"""Floor plans for the procedural scenes: a box list, room shells with doorways, furniture placement.

Everything is host-side float64 metres, z up, the building's inside spanning [0, W] x [0, D] x
[0, H]. A ``BoxList`` collects solid boxes with their materials; ``add_shell`` builds floors,
ceiling and walls (each room lined with its own wall paint, interior walls made of two halves,
door openings cut through them); ``place`` puts a furniture piece in a room by seeded rejection
sampling against the footprints already placed (a free corridor of ``gap`` metres between
pieces) and the door zones.
"""

from __future__ import annotations

import numpy as np

from narutojax.scenes.boxmesh import COORD_DECIMALS
from narutojax.scenes.furniture import Part
from narutojax.scenes.palette import material

OUTER_WALL = 0.2  # thickness of outer walls, floor and ceiling slabs, metres
DOOR_ZONE = 1.0  # depth kept free in front of a doorway, metres
FREE_WALL_GAP = 0.6  # free-standing pieces keep at least min(gap, this) metres from the walls


class BoxList:
    """Accumulates solid boxes (lo, hi), their kind, object index and material, in insertion order."""

    def __init__(self):
        self.lo, self.hi, self.kind, self.role, self.obj, self.mat = [], [], [], [], [], []
        self.objects: list[str] = []  # kind of each furniture object

    def add(self, lo, hi, kind: str, role: str, mat, obj: int = -1):
        lo = np.round(np.asarray(lo, np.float64), COORD_DECIMALS)
        hi = np.round(np.asarray(hi, np.float64), COORD_DECIMALS)
        if np.any(hi - lo < 1e-4):
            raise ValueError(f"degenerate box {kind}/{role}: {lo.tolist()} {hi.tolist()}")
        self.lo.append(lo)
        self.hi.append(hi)
        self.kind.append(kind)
        self.role.append(role)
        self.obj.append(obj)
        self.mat.append(mat)

    def close_slits(self, min_gap: float = 0.01, rounds: int = 8) -> None:
        """Extend furniture boxes across gaps narrower than ``min_gap`` to the box they face.

        Two boxes whose projections overlap on two axes and are 0 < gap < min_gap apart on the third
        leave a slit no camera can look into; the later furniture box grows to touch the other.
        """
        lo, hi = np.array(self.lo), np.array(self.hi)
        movable = np.array(self.obj) >= 0
        for _ in range(rounds):
            sep = np.maximum(lo[None] - hi[:, None], lo[:, None] - hi[None])  # (B, B, 3), < 0: overlap
            facing = (sep < -1e-9).sum(-1) == 2
            slit = facing[..., None] & (sep > 1e-9) & (sep < min_gap - 1e-9)
            pairs = np.argwhere(slit)
            if len(pairs) == 0:
                break
            moved = set()
            for i, j, axis in pairs:
                if i >= j:
                    continue
                k, other = (j, i) if movable[j] else (i, j)
                if not movable[k] or k in moved or other in moved:
                    continue
                if lo[other, axis] >= hi[k, axis]:
                    hi[k, axis] = lo[other, axis]
                else:
                    lo[k, axis] = hi[other, axis]
                moved.add(k)
        self.lo, self.hi = list(lo), list(hi)

    def add_object(self, rng, kind: str, parts: list[Part], offset=(0.0, 0.0, 0.0)) -> int:
        """Add one furniture piece (world-frame parts) with fresh per-role materials; returns its index."""
        index = len(self.objects)
        self.objects.append(kind)
        palette = {}
        for lo, hi, role in parts:
            if role not in palette:
                palette[role] = material(rng, role)
            self.add(np.add(lo, offset), np.add(hi, offset), kind, role, palette[role], index)
        return index


def rotate_parts(parts: list[Part], k: int) -> list[Part]:
    """Rotate parts by k * 90 degrees about z (counter-clockwise seen from above)."""
    out = []
    for lo, hi, role in parts:
        xs, ys = (lo[0], hi[0]), (lo[1], hi[1])
        pts = [(x, y) for x in xs for y in ys]
        for _ in range(k % 4):
            pts = [(-y, x) for x, y in pts]
        px, py = [p[0] for p in pts], [p[1] for p in pts]
        out.append(((min(px), min(py), lo[2]), (max(px), max(py), hi[2]), role))
    return out


def shift_parts(parts: list[Part], dx: float, dy: float, dz: float = 0.0) -> list[Part]:
    """Translate parts (exactly: flush contacts stay flush; BoxList.add rounds the result)."""
    d = np.array([dx, dy, dz], np.float64)
    return [(tuple(np.add(lo, d).tolist()), tuple(np.add(hi, d).tolist()), r) for lo, hi, r in parts]


def footprint(parts: list[Part]) -> np.ndarray:
    """(4,) [x0, y0, x1, y1] of the parts' union; z extent is [min lo_z, max hi_z] via ``height_range``."""
    lo = np.min([p[0] for p in parts], axis=0)
    hi = np.max([p[1] for p in parts], axis=0)
    return np.array([lo[0], lo[1], hi[0], hi[1]])


def centred(parts: list[Part]) -> list[Part]:
    """Parts shifted so their footprint is centred on the origin."""
    x0, y0, x1, y1 = footprint(parts)
    return shift_parts(parts, -(x0 + x1) / 2, -(y0 + y1) / 2)


def _wall_box(room, side: int, thickness: float, ext_lo: float, ext_hi: float, z0: float, z1: float):
    """Liner box outside side ``side`` (0: -y, 1: +x, 2: +y, 3: -x) of room (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = room
    if side == 0:
        return [x0 - ext_lo, y0 - thickness, z0], [x1 + ext_hi, y0, z1]
    if side == 2:
        return [x0 - ext_lo, y1, z0], [x1 + ext_hi, y1 + thickness, z1]
    if side == 1:
        return [x1, y0 - ext_lo, z0], [x1 + thickness, y1 + ext_hi, z1]
    return [x0 - thickness, y0 - ext_lo, z0], [x0, y1 + ext_hi, z1]


def _cut_door(lo, hi, door_lo, door_hi):
    """Pieces of box (lo, hi) left after removing the door box (which spans its thickness from the floor)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(door_hi <= lo) or np.any(door_lo >= hi):
        return [(lo, hi)]
    along = 0 if (hi[0] - lo[0]) > (hi[1] - lo[1]) else 1
    pieces = []
    if door_lo[along] > lo[along]:
        h = hi.copy()
        h[along] = door_lo[along]
        pieces.append((lo.copy(), h))
    if door_hi[along] < hi[along]:
        low = lo.copy()
        low[along] = door_hi[along]
        pieces.append((low, hi.copy()))
    top_lo, top_hi = lo.copy(), hi.copy()
    top_lo[along], top_hi[along], top_lo[2] = door_lo[along], door_hi[along], door_hi[2]
    pieces.append((top_lo, top_hi))
    return pieces


def add_shell(rng, boxes: BoxList, size, rooms, floors, doors, inner_wall: float) -> None:
    """Floors, ceiling and walls of a building of ``size`` (W, D, H) split into rooms.

    rooms: list of (x0, y0, x1, y1) room rectangles tiling the inside with walls of thickness
    ``inner_wall`` between them; floors: floor role per room; doors: list of door boxes
    (lo (3,), hi (3,)) through interior walls, from z = 0 to the door height.
    """
    width, depth, height = size
    t, z0, z1 = OUTER_WALL, -OUTER_WALL, height + OUTER_WALL
    for room, floor in zip(rooms, floors):
        boxes.add([room[0], room[1], -t], [room[2], room[3], 0.0], "floor", floor, material(rng, floor))
    boxes.add([-t, -t, -t], [width + t, depth + t, 0.0], "floor", "floor_base", material(rng, "floor_wood"))
    boxes.add([-t, -t, height], [width + t, depth + t, height + t], "ceiling", "ceiling", material(rng, "ceiling"))
    for room in rooms:
        paint = material(rng, "wall")
        outer = [abs(room[1]) < 1e-9, abs(room[2] - width) < 1e-9, abs(room[3] - depth) < 1e-9, abs(room[0]) < 1e-9]
        thick = [OUTER_WALL if o else inner_wall / 2 for o in outer]
        for side in range(4):
            if side in (1, 3):  # along y: the ends are the -y (side 0) and +y (side 2) liners
                lo, hi = _wall_box(room, side, thick[side], thick[0], thick[2], z0, z1)
            else:
                lo, hi = _wall_box(room, side, thick[side], thick[3], thick[1], z0, z1)
            pieces = [(np.asarray(lo, float), np.asarray(hi, float))]
            for door_lo, door_hi in doors:
                pieces = [p for a, b in pieces for p in _cut_door(a, b, np.asarray(door_lo), np.asarray(door_hi))]
            for a, b in pieces:
                boxes.add(a, b, "wall", "wall", paint)
    base = material(rng, "wall")
    for lo, hi in (
        ([-t, -t, z0], [width + t, 0.0, z1]),
        ([-t, depth, z0], [width + t, depth + t, z1]),
        ([-t, -t, z0], [0.0, depth + t, z1]),
        ([width, -t, z0], [width + t, depth + t, z1]),
    ):
        boxes.add(lo, hi, "wall", "wall_base", base)


def add_ceiling_lights(rng, boxes: BoxList, room, height: float) -> None:
    """Flat light panels (4 cm) on the ceiling, about one per 8 m^2, on a regular grid."""
    x0, y0, x1, y1 = room
    nx = max(1, int(round((x1 - x0) / 3.0)))
    ny = max(1, int(round((y1 - y0) / 3.0)))
    long = rng.uniform() < 0.5
    hw, hd = (0.6, 0.15) if long else (0.3, 0.3)
    mat = material(rng, "light")
    for i in range(nx):
        for j in range(ny):
            cx, cy = x0 + (i + 0.5) * (x1 - x0) / nx, y0 + (j + 0.5) * (y1 - y0) / ny
            cx, cy = round(cx, 3), round(cy, 3)
            boxes.add([cx - hw, cy - hd, height - 0.04], [cx + hw, cy + hd, height], "light", "light", mat)


class Room:
    """A room rectangle and what has been placed in it (footprints, 3-D boxes, door zones)."""

    def __init__(self, rect, height: float, door_zones):
        self.rect = np.asarray(rect, np.float64)
        self.height = height
        self.zones = [np.asarray(z, np.float64) for z in door_zones]  # (4,) rects kept free
        self.placed: list[tuple[np.ndarray, float]] = []  # (footprint (4,), gap)
        self.volumes: list[tuple[np.ndarray, np.ndarray]] = []  # 3-D boxes of placed pieces


def _overlap(a: np.ndarray, b: np.ndarray, margin: float) -> bool:
    return bool(a[0] - margin < b[2] and b[0] < a[2] + margin and a[1] - margin < b[3] and b[1] < a[3] + margin)


def _wall_pose(rng, rect, fp, side):
    """Translation putting a rotated footprint flush against a wall side at a random position along it."""
    x0, y0, x1, y1 = rect
    fx0, fy0, fx1, fy1 = fp
    if side in (0, 2):
        if fx1 - fx0 > x1 - x0:
            return None
        tx = round(float(rng.uniform(x0 - fx0, x1 - fx1)), 3)
        ty = (y0 - fy0) if side == 0 else (y1 - fy1)
    else:
        if fy1 - fy0 > y1 - y0:
            return None
        ty = round(float(rng.uniform(y0 - fy0, y1 - fy1)), 3)
        tx = (x1 - fx1) if side == 1 else (x0 - fx0)
    return float(tx), float(ty)


_SIDE_ROTATION = (2, 3, 0, 1)  # local back (+y) toward wall side 0 (-y), 1 (+x), 2 (+y), 3 (-x)


def place(rng, room: Room, parts: list[Part], mode: str, gap: float, z: float = 0.0, tries: int = 80):
    """Find a pose for a piece (local frame parts) in the room; returns world-frame parts or None.

    mode "wall": back flush against a random wall; "free": anywhere, min(gap, FREE_WALL_GAP) from walls;
    "hang": on a wall at height z (wall art), checked in 3-D against placed pieces and doors.
    Floor pieces keep min(gap, other's gap) metres from every placed footprint and clear of door zones.
    """
    for _ in range(tries):
        if mode == "free":
            k = int(rng.integers(0, 4))
            rotated = rotate_parts(parts, k)
            fp = footprint(rotated)
            margin = min(gap, FREE_WALL_GAP)
            lo_t = room.rect[:2] + margin - fp[:2]
            hi_t = room.rect[2:] - margin - fp[2:]
            if np.any(hi_t < lo_t):
                return None
            t = np.round(rng.uniform(lo_t, hi_t), 3)
        else:
            side = int(rng.integers(0, 4))
            rotated = rotate_parts(parts, _SIDE_ROTATION[side])
            fp = footprint(rotated)
            t = _wall_pose(rng, room.rect, fp, side)
            if t is None:
                continue
        world = shift_parts(rotated, float(t[0]), float(t[1]), z)
        fp = footprint(world)
        lo3 = np.min([p[0] for p in world], axis=0)
        hi3 = np.max([p[1] for p in world], axis=0)
        if mode == "hang":
            if any(np.all(lo3 - 0.1 < vh) and np.all(vl < hi3 + 0.1) for vl, vh in room.volumes):
                continue
            if any(_overlap(fp, zone, 0.1) for zone in room.zones):
                continue
        else:
            if any(_overlap(fp, other, min(gap, g)) for other, g in room.placed):
                continue
            if any(_overlap(fp, zone, 0.05) for zone in room.zones):
                continue
            room.placed.append((fp, gap))
        room.volumes.append((lo3, hi3))
        return world
    return None
