"""Real-scan traits that add solid boxes to a procedural layout before it is meshed.

- ``wall_heavy``: tall cabinets (2.0-2.4 m, 0.4-0.5 m deep, 0.8-1.2 m wide) run along every wall
  of every room wherever the strip in front of the wall is clear of furniture and door zones (the
  wall art they cover is taken down), so the walls (and the cabinet fronts parallel to them)
  out-area the floor;
- ``sealed_space``: a partition wall, floor to ceiling, closes a 0.45-0.55 m deep strip along one
  wall of the first room that has a side without a door zone (never the outer wall ``open_side``
  removes); the
  furniture in the strip is taken out. No camera can see into it, yet its inside is surface of
  the ground-truth mesh (as a closed duct or closet of a real scan). It is narrower than twice
  the default start clearance (0.3 m), so no sampled start falls inside.

The boxes are part of the layout (``layout_space`` free-space queries see them). Each trait draws
from its own stream (``traits._rng``), so it changes nothing else of the scene.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from narutojax.scenes.floorplan import DOOR_ZONE
from narutojax.scenes.palette import material

SHELL_KINDS = ("floor", "ceiling", "wall", "light")
UNIT_WIDTH = (0.8, 1.2)
UNIT_DEPTH = (0.4, 0.5)
UNIT_HEIGHT = (2.0, 2.4)
UNIT_CLEARANCE = 0.05  # metres kept between a cabinet and the furniture already placed
SEALED_DEPTH = (0.45, 0.55)
PARTITION = 0.1  # partition wall thickness, metres


def _overlaps(lo, hi, box_lo, box_hi, margin: float) -> bool:
    return bool(np.any(np.all((lo - margin < box_hi) & (box_lo < hi + margin), axis=1))) if len(box_lo) else False


def _door_zones(layout) -> tuple[np.ndarray, np.ndarray]:
    """Door boxes grown by ``DOOR_ZONE`` across the wall (x and y), (D, 3) lo and hi."""
    doors = np.asarray(layout.doors, np.float64).reshape(-1, 2, 3)
    grow = np.array([DOOR_ZONE, DOOR_ZONE, 0.0])
    return doors[:, 0] - grow, doors[:, 1] + grow


def _strip(rect, side: int, start: float, length: float, depth: float, z0: float, z1: float):
    """The box (lo (3,), hi (3,)) of a strip along wall ``side`` (0: y = y0, 1: x = x1, 2: y = y1,
    3: x = x0) of a room rect (x0, y0, x1, y1), ``start`` .. ``start + length`` along the wall."""
    x0, y0, x1, y1 = rect
    if side == 0:
        return np.array([start, y0, z0]), np.array([start + length, y0 + depth, z1])
    if side == 2:
        return np.array([start, y1 - depth, z0]), np.array([start + length, y1, z1])
    if side == 1:
        return np.array([x1 - depth, start, z0]), np.array([x1, start + length, z1])
    return np.array([x0, start, z0]), np.array([x0 + depth, start + length, z1])


def _append(layout, boxes: list[tuple], drop: np.ndarray | None = None):
    """The layout with its boxes where ``drop`` is false, then ``boxes`` (lo, hi, kind, role, material, object) appended."""
    keep = np.ones(len(layout.box_lo), bool) if drop is None else ~drop
    lo = np.concatenate([layout.box_lo[keep], np.array([b[0] for b in boxes]).reshape(-1, 3)])
    hi = np.concatenate([layout.box_hi[keep], np.array([b[1] for b in boxes]).reshape(-1, 3)])
    index = np.flatnonzero(keep)
    return dataclasses.replace(
        layout,
        box_lo=np.round(lo, 4),
        box_hi=np.round(hi, 4),
        box_kind=tuple(layout.box_kind[i] for i in index) + tuple(b[2] for b in boxes),
        box_role=tuple(layout.box_role[i] for i in index) + tuple(b[3] for b in boxes),
        box_object=np.concatenate([layout.box_object[keep], np.array([b[5] for b in boxes], np.int64)]),
        objects=layout.objects + tuple("cabinet" for b in boxes if b[5] >= 0),
        box_material=tuple(layout.box_material[i] for i in index) + tuple(b[4] for b in boxes),
    )


def wall_heavy(layout, rng: np.random.Generator):
    """The layout with tall cabinets along every wall where there is room (see the module docstring)."""
    kinds = np.array(layout.box_kind)
    furniture = ~np.isin(kinds, SHELL_KINDS + ("painting",))
    taken_lo, taken_hi = layout.box_lo[furniture], layout.box_hi[furniture]
    zone_lo, zone_hi = _door_zones(layout)
    added: list[tuple] = []
    next_object = len(layout.objects)
    for room in np.asarray(layout.rooms, np.float64):
        rect = (room[0, 0], room[0, 1], room[1, 0], room[1, 1])
        ceiling = room[1, 2]
        for side in range(4):
            begin, end = (rect[0], rect[2]) if side in (0, 2) else (rect[1], rect[3])
            pos = begin
            while pos < end - UNIT_WIDTH[0]:
                width = min(float(np.round(rng.uniform(*UNIT_WIDTH), 3)), end - pos)
                depth = float(np.round(rng.uniform(*UNIT_DEPTH), 3))
                height = float(np.round(rng.uniform(UNIT_HEIGHT[0], min(UNIT_HEIGHT[1], ceiling - 0.3)), 3))
                lo, hi = _strip(rect, side, pos, width, depth, 0.0, height)
                units_lo = np.array([b[0] for b in added]).reshape(-1, 3)
                units_hi = np.array([b[1] for b in added]).reshape(-1, 3)
                clear = not (
                    _overlaps(lo, hi, taken_lo, taken_hi, UNIT_CLEARANCE)
                    or _overlaps(lo, hi, zone_lo, zone_hi, 0.0)
                    or _overlaps(lo + 1e-6, hi - 1e-6, units_lo, units_hi, 0.0)
                )
                if clear:
                    added.append((lo, hi, "cabinet", "paint", material(rng, "paint"), next_object))
                    next_object += 1
                    pos += width
                else:
                    pos += 0.2
    units_lo = np.array([b[0] for b in added]).reshape(-1, 3)
    units_hi = np.array([b[1] for b in added]).reshape(-1, 3)
    art = np.flatnonzero(kinds == "painting")
    covered = [i for i in art if _overlaps(layout.box_lo[i], layout.box_hi[i], units_lo, units_hi, 0.0)]
    objects = np.asarray(layout.box_object)
    drop = np.isin(objects, np.unique(objects[covered])) & (objects >= 0) if covered else None
    return _append(layout, added, drop)


def sealed_space(layout, rng: np.random.Generator, open_side: tuple[int, bool]):
    """The layout with a sealed strip along one wall of the first room (see the module docstring).

    open_side: (axis, at the low end) of the wall ``open_side`` removes (``traits.open_side``), never chosen."""
    interior = np.asarray(layout.interior, np.float64)
    zone_lo, zone_hi = _door_zones(layout)
    depth = float(np.round(rng.uniform(*SEALED_DEPTH), 3))
    open_wall = {(1, True): 0, (0, False): 1, (1, False): 2, (0, True): 3}[(int(open_side[0]), bool(open_side[1]))]
    sides = [int(s) for s in rng.permutation(4)]
    for room, side in ((r, s) for r in np.asarray(layout.rooms, np.float64) for s in sides):
        rect = (room[0, 0], room[0, 1], room[1, 0], room[1, 1])
        begin, end = (rect[0], rect[2]) if side in (0, 2) else (rect[1], rect[3])
        lo, hi = _strip(rect, side, begin, end - begin, depth + PARTITION, room[0, 2], room[1, 2])
        outer = np.isclose([rect[1], rect[2], rect[3], rect[0]][side], [interior[0, 1], interior[1, 0], interior[1, 1], interior[0, 0]][side])
        if side == open_wall and outer or _overlaps(lo, hi, zone_lo, zone_hi, 0.0):
            continue
        axis = 1 if side in (0, 2) else 0
        wall_lo, wall_hi = lo.copy(), hi.copy()
        if side in (0, 3):  # the strip starts at the wall's low coordinate: the partition is its far end
            wall_lo[axis] = hi[axis] - PARTITION
        else:
            wall_hi[axis] = lo[axis] + PARTITION
        objects = np.asarray(layout.box_object)
        hit = np.all((layout.box_lo < hi) & (lo < layout.box_hi), axis=1) & (objects >= 0)
        drop = np.isin(objects, np.unique(objects[hit])) & (objects >= 0)
        return _append(layout, [(wall_lo, wall_hi, "wall", "wall", material(rng, "wall"), -1)], drop)
    return layout
