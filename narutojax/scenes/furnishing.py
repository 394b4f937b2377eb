"""What the procedural presets' rooms are furnished with: furniture groups (a sofa with its coffee
table, a table with its chairs, a desk with its chair, a bed with its night stands) built from
``narutojax.scenes.furniture`` parts in a local frame (back at +y), ``ITEMS`` naming every placeable
item, and the room programs (``ROOM``, ``OFFICE``, ``LIVING``, ``KITCHEN``, ``BEDROOM``) that
``narutojax.scenes.procedural`` places in order.

A program entry is (item, or "a|b" alternatives tried in turn; placement mode, "wall" or "free";
corridor gap kept free in front, metres; probability that the item is placed at all). Every item is a
function of the layout's ``np.random.Generator``, so a (preset, seed) still gives the same bytes.
"""

from __future__ import annotations

from narutojax.scenes import furniture as fu
from narutojax.scenes.floorplan import centred, rotate_parts, shift_parts


def _lounge(rng):
    seats = int(rng.integers(2, 4))
    parts = fu.sofa(rng, round(seats * 0.62 + 0.4, 3), seats)
    front = min(p[0][1] for p in parts)
    w, d = round(rng.uniform(0.9, 1.2), 3), round(rng.uniform(0.5, 0.65), 3)
    table = fu.table(rng, w, d, round(rng.uniform(0.4, 0.46), 3), leg=round(rng.uniform(0.035, 0.05), 3))
    return parts + shift_parts(table, 0.0, front - 0.42 - d / 2)


def _dining(rng, long_side=2, width=(1.2, 1.6), depth=(0.8, 0.95)):
    w, d = round(rng.uniform(*width), 3), round(rng.uniform(*depth), 3)
    parts = fu.table(rng, w, d, round(rng.uniform(0.73, 0.77), 3))
    chair = fu.chair(rng)
    cd = max(p[1][1] for p in chair) - min(p[0][1] for p in chair)
    for sign in (-1, 1):
        for k in range(long_side):
            x = (k + 0.5) * w / long_side - w / 2
            rotated = rotate_parts(chair, 2 if sign < 0 else 0)
            parts += shift_parts(rotated, x, sign * (d / 2 + 0.1 + cd / 2))
    if rng.uniform() < 0.5:
        parts += shift_parts(rotate_parts(chair, 1), -(w / 2 + 0.1 + cd / 2), 0.0)
    return centred(parts)


def _meeting(rng):
    return _dining(rng, long_side=3, width=(1.8, 2.2))


def _bistro(rng):
    return _dining(rng, long_side=1, width=(0.75, 0.95), depth=(0.7, 0.8))


def _desk_set(rng):
    w, d = round(rng.uniform(1.2, 1.6), 3), round(rng.uniform(0.65, 0.8), 3)
    parts = fu.desk(rng, w, d)
    return centred(parts + shift_parts(rotate_parts(fu.office_chair(rng), 2), round(rng.uniform(-0.2, 0.2), 3), -d / 2 - 0.38))


def _bed_set(rng):
    parts = fu.bed(rng)
    x0, x1 = min(p[0][0] for p in parts), max(p[1][0] for p in parts)
    back = max(p[1][1] for p in parts)
    for side in (-1, 1) if rng.uniform() < 0.7 else (1,):
        w, d, h = round(rng.uniform(0.4, 0.5), 3), 0.4, round(rng.uniform(0.48, 0.56), 3)
        stand = fu.cabinet(rng, w, d, h, 1) + fu.table_lamp(rng, 0.0, 0.0, h)
        x = x1 + 0.08 + w / 2 if side > 0 else x0 - 0.08 - w / 2
        parts += shift_parts(stand, x, back - d / 2)
    return centred(parts)


ITEMS = {
    "lounge": _lounge,
    "dining": _dining,
    "meeting": _meeting,
    "bistro": _bistro,
    "desk": _desk_set,
    "bed": _bed_set,
    "sofa": lambda rng: fu.sofa(rng, round(rng.uniform(1.6, 2.2), 3), 3),
    "armchair": lambda rng: fu.sofa(rng, round(rng.uniform(0.85, 1.0), 3), 1),
    "tv": lambda rng: fu.tv_stand(rng, round(rng.uniform(1.4, 1.9), 3)),
    "shelf": lambda rng: fu.shelf(rng, round(rng.uniform(0.7, 1.2), 3), round(rng.uniform(1.5, 2.1), 3)),
    "cabinet": lambda rng: fu.cabinet(
        rng, round(rng.uniform(0.8, 1.4), 3), round(rng.uniform(0.4, 0.5), 3), round(rng.uniform(0.7, 1.0), 3), 2
    ),
    "wardrobe": lambda rng: fu.cabinet(rng, round(rng.uniform(1.0, 1.6), 3), 0.6, round(rng.uniform(1.9, 2.1), 3), 3),
    "counter": lambda rng: fu.counter(rng, round(rng.uniform(1.8, 2.6), 3)),
    "floor_lamp": fu.floor_lamp,
    "plant": fu.plant,
    "boxes": fu.box_stack,
}

# (item or "a|b" alternatives tried in turn, placement mode, corridor gap in metres, probability), in placement order
LIVING = (
    ("lounge", "wall", 0.8, 1.0),
    ("tv", "wall", 0.8, 0.8),
    ("shelf", "wall", 0.6, 1.0),
    ("armchair", "wall", 0.6, 0.6),
    ("shelf", "wall", 0.6, 0.5),
    ("cabinet", "wall", 0.6, 0.5),
    ("floor_lamp", "wall", 0.3, 1.0),
    ("plant", "wall", 0.3, 1.0),
    ("plant", "wall", 0.3, 0.6),
    ("boxes", "wall", 0.3, 0.8),
    ("boxes", "wall", 0.3, 0.5),
)
ROOM = LIVING[:1] + (("dining", "free", 0.8, 0.8),) + LIVING[1:]
OFFICE = (
    ("meeting", "free", 0.8, 0.9),
    ("desk", "wall", 0.7, 1.0),
    ("desk", "wall", 0.7, 1.0),
    ("sofa", "wall", 0.8, 1.0),
    ("desk", "wall", 0.7, 1.0),
    ("desk", "wall", 0.7, 0.9),
    ("desk", "wall", 0.7, 0.6),
    ("shelf", "wall", 0.6, 1.0),
    ("shelf", "wall", 0.6, 0.8),
    ("cabinet", "wall", 0.6, 0.8),
    ("shelf", "wall", 0.6, 0.5),
    ("floor_lamp", "wall", 0.3, 1.0),
    ("plant", "wall", 0.3, 1.0),
    ("plant", "wall", 0.3, 0.8),
    ("plant", "wall", 0.3, 0.5),
    ("boxes", "wall", 0.3, 0.8),
    ("boxes", "wall", 0.3, 0.6),
)
KITCHEN = (
    ("counter", "wall", 0.8, 1.0),
    ("dining|bistro", "free", 0.8, 1.0),
    ("shelf", "wall", 0.6, 0.6),
    ("cabinet", "wall", 0.6, 0.5),
    ("plant", "wall", 0.3, 0.8),
    ("boxes", "wall", 0.3, 0.6),
)
BEDROOM = (
    ("bed", "wall", 0.8, 1.0),
    ("wardrobe", "wall", 0.7, 0.9),
    ("desk", "wall", 0.7, 0.6),
    ("shelf", "wall", 0.6, 0.5),
    ("plant", "wall", 0.3, 0.7),
    ("floor_lamp", "wall", 0.3, 0.5),
    ("boxes", "wall", 0.3, 0.7),
)
