"""Seeded procedural indoor scenes: closed rooms, furniture, patterned vertex colours.

``make_procedural(preset, seed)`` builds a ``Scene`` named ``procedural:<preset>:<seed>``:

- ``room``: one Replica-room-like living room, about 7 x 4 x 3 m;
- ``office``: about 7 x 6 x 3 m, desks with monitors and office chairs, a meeting table, shelves,
  a sofa, cabinets, plants;
- ``apartment``: about 12 x 8.5 x 2.8 m (~100 m^2, MP3D-like), a living room, a kitchen with
  dining table and two bedrooms, joined by doorways (>= 0.9 m wide, >= 2.1 m high).

Geometry is a union of axis-aligned boxes (``floorplan``, ``furniture``) meshed by ``boxmesh``:
only the surfaces a free point can see are emitted (the inside of the shell, both sides of the
interior walls and their door reveals, no object bottoms on the floor, no hidden or coplanar
faces), as quads of 5-10 cm carrying patterned per-vertex colours (``palette``). Thin parts
(table and chair legs, lamp poles, plant stems, monitor necks) are 2-5 cm wide. Everything is
float64 from ``np.random.default_rng(seed)``, cast to float32 at the end: the same (preset,
seed) gives the same bytes everywhere. ``narutojax.scenes.layout_space`` answers free-space
queries on the layout (``sample_free_points``: start positions clear of all geometry).

Variants with real-scan traits (``traits``: open_ceiling, holes, open_side, noise, tilt) are
named ``procedural:<preset>:<seed>:<trait>,<trait>...``; their bound stays the closed scene's
(mesh box plus 0.1 m, after noise and tilt), so rays leaving through an opening leave the bound.
``layout_space.layout_of`` gives the layout only while it still describes the mesh in its world
frame (not after ``tilt`` or any ``scene.up_axis`` / ``scene.rotation`` transform);
``layout_space.sample_free_points`` refuses the others, and callers use
``narutojax.sim.free_space.sample_free_points`` instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from narutojax.scenes import furnishing
from narutojax.scenes import furniture as fu
from narutojax.scenes import layout_traits as lt
from narutojax.scenes import traits as tr
from narutojax.scenes.base import Scene, SceneError, make_scene
from narutojax.scenes.boxmesh import paint_quads, visible_quads
from narutojax.scenes.floorplan import (
    DOOR_ZONE,
    BoxList,
    Room,
    add_ceiling_lights,
    add_shell,
    centred,
    place,
)

PRESETS = ("room", "office", "apartment")
INNER_WALL = 0.1  # interior wall thickness of the apartment, metres
DOOR_HEIGHT = 2.1  # minimum door opening height, metres
DOOR_WIDTH = 0.9  # minimum door opening width, metres


@dataclass(frozen=True, eq=False)
class ProceduralLayout:
    """What a procedural scene is made of, for free-space queries and tests.

    interior: (2, 3) [lo, hi] of the building's inside; rooms: (R, 2, 3) room interiors (floor to
    ceiling); doors: (D, 2, 3) door openings through interior walls; box_lo, box_hi: (B, 3) every
    solid box (slabs, walls, furniture parts; free space = interior minus their union);
    box_kind / box_role: (B,) labels; box_object: (B,) furniture index or -1; objects: kind per
    furniture index; box_material: (B,) rows (pattern, color_a, color_b, scale, grain, cell).
    """

    preset: str
    seed: int
    interior: np.ndarray
    rooms: np.ndarray
    room_names: tuple
    doors: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    box_kind: tuple
    box_role: tuple
    box_object: np.ndarray
    objects: tuple
    box_material: tuple


def _u(rng, a, b):
    return round(float(rng.uniform(a, b)), 3)


def _apartment_plan(rng):
    """Four rooms: living (-x, -y), kitchen (-x, +y), bedrooms (+x, +y) and (+x, -y), with doorways."""
    width, depth, height = _u(rng, 11.7, 12.3), _u(rng, 8.2, 8.8), _u(rng, 2.75, 2.85)
    a, b, c, h = _u(rng, 6.6, 7.4), _u(rng, 3.2, 3.8), _u(rng, 5.0, 5.6), INNER_WALL / 2
    rooms = [(0.0, 0.0, a - h, c - h), (0.0, c + h, a - h, depth), (a + h, b + h, width, depth), (a + h, 0.0, width, b - h)]
    names = ("living", "kitchen", "bedroom", "bedroom")

    def door_x(y0, y1, w):  # a door through the wall x = a, within y in [y0, y1]
        s = _u(rng, y0 + 0.25, y1 - 0.25 - w)
        return ([a - h, s, 0.0], [a + h, round(s + w, 3), _u(rng, DOOR_HEIGHT, 2.2)])

    doors = [door_x(0.0, b - h, _u(rng, DOOR_WIDTH, 1.0))]
    w = _u(rng, DOOR_WIDTH, 1.0)
    if (c - b) - 2 * h >= w + 0.5 and rng.uniform() < 0.5:  # second bedroom opens on the living room
        doors.append(door_x(b + h, c - h, w))
    else:  # or on the kitchen
        doors.append(door_x(c + h, depth, w))
    w = _u(rng, 1.2, 1.8)
    s = _u(rng, 0.4, a - h - 0.4 - w)
    doors.append(([s, c - h, 0.0], [round(s + w, 3), c + h, _u(rng, DOOR_HEIGHT, 2.3)]))
    floors = (str(rng.choice(["floor_wood", "carpet"])), "floor_tile", "carpet", str(rng.choice(["floor_wood", "carpet"])))
    return (width, depth, height), rooms, names, floors, doors, (furnishing.LIVING, furnishing.KITCHEN, furnishing.BEDROOM, furnishing.BEDROOM)


def _door_zones(rect, doors):
    """Rectangles inside room ``rect`` in front of each doorway that opens into it."""
    zones = []
    for lo, hi in doors:
        n = 0 if hi[0] - lo[0] < hi[1] - lo[1] else 1  # the wall's normal axis
        s = 1 - n
        if not (lo[s] < rect[s + 2] and hi[s] > rect[s]):
            continue
        zone = np.zeros(4)
        zone[s], zone[s + 2] = lo[s] - 0.2, hi[s] + 0.2
        if abs(rect[n] - hi[n]) < 1e-6:
            zone[n], zone[n + 2] = hi[n], hi[n] + DOOR_ZONE
        elif abs(rect[n + 2] - lo[n]) < 1e-6:
            zone[n], zone[n + 2] = lo[n] - DOOR_ZONE, lo[n]
        else:
            continue
        zones.append(zone)
    return zones


def check_preset(preset: str) -> str:
    """Return ``preset`` if it is a known preset, else raise SceneError naming it and the known ones."""
    if preset not in PRESETS:
        raise SceneError(f"unknown procedural preset {preset!r}; known presets: {', '.join(PRESETS)}")
    return preset


def procedural_layout(preset: str, seed: int = 0) -> ProceduralLayout:
    """The box layout of a procedural scene (cheap: no mesh). Raises SceneError for unknown presets."""
    check_preset(preset)
    if int(seed) != seed or seed < 0:
        raise SceneError(f"procedural:{preset}: seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    rng = np.random.default_rng([seed, PRESETS.index(preset)])
    if preset == "apartment":
        size, rooms, names, floors, doors, programs = _apartment_plan(rng)
    else:
        size = (
            (_u(rng, 6.7, 7.3), _u(rng, 3.8, 4.2), _u(rng, 2.9, 3.1))
            if preset == "room"
            else (_u(rng, 6.7, 7.3), _u(rng, 5.7, 6.3), _u(rng, 2.9, 3.1))
        )
        rooms, names, doors = [(0.0, 0.0, size[0], size[1])], (preset,), []
        floors = (str(rng.choice(["floor_wood", "carpet"] if preset == "room" else ["floor_tile", "carpet"])),)
        programs = (furnishing.ROOM if preset == "room" else furnishing.OFFICE,)
    boxes = BoxList()
    add_shell(rng, boxes, size, rooms, floors, doors, INNER_WALL)
    for rect in rooms:
        add_ceiling_lights(rng, boxes, rect, size[2])
    for rect, program in zip(rooms, programs):
        room = Room(rect, size[2], _door_zones(rect, doors))
        for name, mode, gap, prob in program:
            if rng.uniform() >= prob:
                continue
            for option in name.split("|"):
                world = place(rng, room, centred(furnishing.ITEMS[option](rng)), mode, gap)
                if world is not None:
                    boxes.add_object(rng, option, world)
                    break
        for _ in range(int(rng.integers(1, 4))):
            w, h = _u(rng, 0.5, 1.2), _u(rng, 0.4, 0.8)
            z = _u(rng, 1.2, min(1.7, size[2] - 0.2 - h))
            world = place(rng, room, fu.painting(rng, w, h), "hang", 0.0, z=z)
            if world is not None:
                boxes.add_object(rng, "painting", world)
    boxes.close_slits()
    lo, hi = np.array(boxes.lo), np.array(boxes.hi)
    rooms3 = np.array([[[r[0], r[1], 0.0], [r[2], r[3], size[2]]] for r in rooms])
    doors3 = np.array([[d[0], d[1]] for d in doors], np.float64).reshape(-1, 2, 3)
    if preset == "apartment":  # mirror the plan by the seed
        for axis in (0, 1):
            if rng.uniform() < 0.5:
                ext = size[axis]
                lo[:, axis], hi[:, axis] = ext - hi[:, axis], ext - lo[:, axis]
                for arr in (rooms3, doors3):
                    arr[:, 0, axis], arr[:, 1, axis] = ext - arr[:, 1, axis], ext - arr[:, 0, axis].copy()
    return ProceduralLayout(
        preset=preset,
        seed=seed,
        interior=np.array([[0.0, 0.0, 0.0], list(size)]),
        rooms=np.round(rooms3, 4),
        room_names=tuple(names),
        doors=np.round(doors3, 4),
        box_lo=np.round(lo, 4),
        box_hi=np.round(hi, 4),
        box_kind=tuple(boxes.kind),
        box_role=tuple(boxes.role),
        box_object=np.array(boxes.obj, np.int64),
        objects=tuple(boxes.objects),
        box_material=tuple(boxes.mat),
    )


def traited_layout(preset: str, seed: int = 0, traits=()) -> ProceduralLayout:
    """``procedural_layout`` with the boxes of the layout traits (``wall_heavy``, ``sealed_space``:
    ``narutojax.scenes.layout_traits``) added; the other traits act on the mesh (``mesh_layout``)."""
    layout = procedural_layout(preset, seed)
    index = PRESETS.index(layout.preset)
    if "wall_heavy" in traits:
        layout = lt.wall_heavy(layout, tr._rng(layout.seed, index, "wall_heavy"))
    if "sealed_space" in traits:
        layout = lt.sealed_space(layout, tr._rng(layout.seed, index, "sealed_space"), tr.open_side_wall(layout.seed, index))
    return layout


def scene_name(preset: str, seed: int, traits=()) -> str:
    """``procedural:<preset>:<seed>`` plus ``:<trait>,<trait>...`` when there are traits."""
    base = f"procedural:{preset}:{int(seed)}"
    return f"{base}:{','.join(traits)}" if traits else base


def parse_spec(spec: str) -> tuple[str, int, tuple[str, ...]]:
    """``procedural:<preset>[:<seed>[:<trait>,<trait>...]]`` -> (preset, seed, traits in ``traits.TRAITS`` order).

    An empty seed is 0. Raises SceneError naming the spec for a bad seed, an unknown preset or trait.
    """
    kind, _, rest = spec.partition(":")
    parts = rest.split(":")
    if kind != "procedural" or len(parts) > 3:
        raise SceneError(f"scene spec {spec!r}: expected procedural:<preset>[:<seed>[:<trait>,<trait>...]]")
    preset = check_preset(parts[0])
    seed_text = parts[1] if len(parts) > 1 else ""
    try:
        seed = int(seed_text) if seed_text else 0
    except ValueError:
        raise SceneError(f"scene spec {spec!r}: seed {seed_text!r} is not an integer") from None
    traits = tr.parse_traits(parts[2], f"scene spec {spec!r}") if len(parts) > 2 else ()
    if len(parts) > 2 and not traits:
        raise SceneError(f"scene spec {spec!r}: empty trait list; known traits: {', '.join(tr.TRAITS)}")
    return preset, seed, traits


def _quads(layout: ProceduralLayout):
    """Visible quads of a layout: corners (Q, 4, 3) float64, owner box (Q,), colours (Q, 4, 3)."""
    mats = layout.box_material
    pattern = np.array([m[0] for m in mats], np.int64)
    color_a, color_b = np.array([m[1] for m in mats]), np.array([m[2] for m in mats])
    scale, grain, cell = (np.array([m[k] for m in mats], np.float64) for k in (3, 4, 5))
    corners, owner = visible_quads(layout.box_lo, layout.box_hi, cell, layout.interior[0], layout.interior[1])
    return corners, owner, paint_quads(corners, owner, pattern, color_a, color_b, scale, grain, layout.seed)


def openings(preset: str, seed: int = 0) -> dict:
    """Where the opening traits cut a procedural scene, in layout coordinates (for tests and reports).

    -> {"holes": (H, 2, 3) hole boxes [lo, hi] (2-4 in outer walls, then the floor hole),
        "open_side": (axis, at_low_end) of the removed outer wall}.
    """
    layout = procedural_layout(preset, seed)
    corners = _quads(layout)[0]
    index = PRESETS.index(preset)
    return {"holes": tr.holes(corners, layout, seed, index)[1], "open_side": tr.open_side(corners, layout, seed, index)[1]}


def mesh_layout(layout: ProceduralLayout, traits=(), orient=None) -> Scene:
    """Mesh a layout: visible box faces as 2 triangles per grid cell, with patterned vertex colours.

    traits: names from ``traits.TRAITS`` (applied in that order, see ``narutojax.scenes.traits``);
    orient: None, or a function (vertices (V, 3) float32, faces (F, 3)) -> (4, 4) ``to_world``
    applied to the variant mesh (``scene.up_axis`` / ``scene.rotation``). The bound is the box of
    the closed mesh (with the same noise, tilt and orientation) plus 0.1 m.
    """
    traits = tuple(t for t in tr.TRAITS if t in tuple(traits))
    corners, owner, colors = _quads(layout)
    index = PRESETS.index(layout.preset)
    drop = np.zeros(len(corners), bool)
    if "open_ceiling" in traits:
        drop |= tr.open_ceiling(corners, owner, layout)
    if "holes" in traits:
        drop |= tr.holes(corners, layout, layout.seed, index)[0]
    if "open_side" in traits:
        drop |= tr.open_side(corners, layout, layout.seed, index)[0]
    points = corners.reshape(-1, 3)
    if "noise" in traits:
        points = points + tr.noise_offsets(points, layout.seed, index)
    if "yaw" in traits:
        points = tr.transform_exact(points, tr.yaw_transform(layout, layout.seed, index))
    if "tilt" in traits:
        points = tr.transform_exact(points, tr.tilt_transform(layout, layout.seed, index))
    keep = np.repeat(~drop, 4)
    vertices = points[keep]
    quad = np.arange(len(vertices), dtype=np.int64).reshape(-1, 4)
    faces = quad[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)
    if "random_winding" in traits:
        faces = tr.random_winding(faces, layout.seed, index)
    name = scene_name(layout.preset, layout.seed, traits)
    to_world = None
    if orient is not None:
        to_world = np.asarray(orient(vertices.astype(np.float32), faces), np.float64)
        points = tr.transform_exact(points, to_world)
        vertices = points[keep]
    closed = points.astype(np.float32)
    bound = np.stack([closed.min(axis=0) - 0.1, closed.max(axis=0) + 0.1], axis=1)
    return make_scene(vertices, faces, name, bound=bound, to_world=to_world, vertex_colors=colors.reshape(-1, 3)[keep])


def make_procedural_with_layout(preset: str, seed: int = 0, traits=(), orient=None) -> tuple[Scene, ProceduralLayout]:
    """The scene ``procedural:<preset>:<seed>[:<traits>]`` and its layout (room boxes, solid boxes).

    The layout is in the generator's frame; ``layout_of(scene)`` says whether it describes the mesh.
    """
    layout = traited_layout(preset, seed, traits)
    return mesh_layout(layout, traits, orient), layout


def make_procedural(preset: str, seed: int = 0, traits=(), orient=None) -> Scene:
    """A seeded procedural indoor scene (presets: room, office, apartment); bound = mesh box + 0.1 m.

    traits: real-scan traits (``narutojax.scenes.traits.TRAITS``); orient: see ``mesh_layout``.
    """
    return make_procedural_with_layout(preset, seed, traits, orient)[0]
