"""Furniture as lists of axis-aligned box parts, in a local frame.

Local frame: metres, z up from the floor (z = 0), the footprint centred on the origin in x and y,
the front toward -y and the back (the side put against a wall) at the largest y. A part is
``(lo, hi, role)`` with lo, hi 3-tuples and role a material slot name (``"wood"``, ``"fabric"``,
``"metal"``, ...); parts of one piece may overlap (the mesher emits the union's surface). Sizes
are drawn from the given numpy Generator, rounded to millimetres. Thin parts (legs, poles, necks)
are 2-5 cm wide.
"""

from __future__ import annotations

import numpy as np

Part = tuple[tuple[float, float, float], tuple[float, float, float], str]


def _mm(x: float) -> float:
    return float(np.round(x, 3))


def _u(rng: np.random.Generator, a: float, b: float) -> float:
    return _mm(rng.uniform(a, b))


def _box(x0, y0, z0, x1, y1, z1, role: str) -> Part:
    return ((float(x0), float(y0), float(z0)), (float(x1), float(y1), float(z1)), role)


def _legs(w: float, d: float, h: float, leg: float, inset: float, role: str) -> list[Part]:
    """Four square legs of side ``leg`` under a w x d top, from z = 0 to h."""
    xs = (-w / 2 + inset, w / 2 - inset - leg)
    ys = (-d / 2 + inset, d / 2 - inset - leg)
    return [_box(x, y, 0.0, x + leg, y + leg, h, role) for x in xs for y in ys]


def table(rng, w: float, d: float, h: float, leg: float | None = None) -> list[Part]:
    """A top of thickness 3-4 cm on four legs (3-4.5 cm square)."""
    leg = _u(rng, 0.03, 0.045) if leg is None else leg
    top = _u(rng, 0.03, 0.04)
    return [_box(-w / 2, -d / 2, h - top, w / 2, d / 2, h, "wood"), *_legs(w, d, h - top, leg, 0.03, "leg")]


def chair(rng) -> list[Part]:
    """Four 2.5-3 cm legs, a seat at 43-47 cm, back posts and a back panel at the back (+y)."""
    w, d, seat_h = _u(rng, 0.42, 0.48), _u(rng, 0.42, 0.48), _u(rng, 0.43, 0.47)
    leg, seat_t, back_h = _u(rng, 0.025, 0.03), 0.04, _u(rng, 0.38, 0.48)
    parts = [_box(-w / 2, -d / 2, seat_h - seat_t, w / 2, d / 2, seat_h, "fabric")]
    parts += _legs(w, d, seat_h - seat_t, leg, 0.01, "leg")
    for x in (-w / 2 + 0.01, w / 2 - 0.01 - leg):
        parts.append(_box(x, d / 2 - 0.01 - leg, seat_h, x + leg, d / 2 - 0.01, seat_h + back_h, "leg"))
    parts.append(_box(-w / 2 + 0.01, d / 2 - 0.03, seat_h + 0.12, w / 2 - 0.01, d / 2 - 0.01, seat_h + back_h, "wood"))
    return parts


def office_chair(rng) -> list[Part]:
    """Cross base, a 4 cm column, a seat and a back."""
    r, seat_h = _u(rng, 0.26, 0.3), _u(rng, 0.45, 0.5)
    w = _u(rng, 0.46, 0.52)
    parts = [
        _box(-r, -0.025, 0.03, r, 0.025, 0.07, "metal"),
        _box(-0.025, -r, 0.03, 0.025, r, 0.07, "metal"),
        _box(-0.02, -0.02, 0.07, 0.02, 0.02, seat_h - 0.07, "metal"),
        _box(-w / 2, -w / 2, seat_h - 0.07, w / 2, w / 2, seat_h, "fabric"),
        _box(-w / 2 + 0.02, w / 2 - 0.06, seat_h + 0.05, w / 2 - 0.02, w / 2, seat_h + 0.5, "fabric"),
        _box(-0.02, w / 2 - 0.05, seat_h, 0.02, w / 2 - 0.01, seat_h + 0.05, "metal"),
    ]
    for cx, cy in ((-(r - 0.02), 0.0), (r - 0.02, 0.0), (0.0, -(r - 0.02)), (0.0, r - 0.02)):  # casters
        parts.append(_box(cx - 0.02, cy - 0.02, 0.0, cx + 0.02, cy + 0.02, 0.03, "metal"))
    return parts


def desk(rng, w: float, d: float) -> list[Part]:
    """A desk (legs, optional drawer pedestal) with a monitor (thin neck) and a keyboard on top."""
    h = _u(rng, 0.72, 0.76)
    parts = table(rng, w, d, h)
    top = parts[0][0][2]
    if rng.uniform() < 0.6:
        pw = _u(rng, 0.38, 0.45)
        x0 = w / 2 - 0.1 - pw if rng.uniform() < 0.5 else -w / 2 + 0.1  # clear of the legs
        parts.append(_box(x0, -d / 2 + 0.1, 0.0, x0 + pw, d / 2 - 0.06, top - 0.05, "paint"))
        for k in range(3):  # drawer fronts with a gap between them
            z0 = 0.05 + k * (top - 0.1) / 3
            parts.append(
                _box(x0 + 0.02, -d / 2 + 0.08, z0 + 0.01, x0 + pw - 0.02, -d / 2 + 0.1, z0 + (top - 0.1) / 3 - 0.01, "wood")
            )
    sw, mx = _u(rng, 0.5, 0.7), _u(rng, -0.15, 0.15)
    parts += [
        _box(mx - 0.11, d / 2 - 0.3, h, mx + 0.11, d / 2 - 0.12, h + 0.02, "metal"),
        _box(mx - 0.02, d / 2 - 0.2, h + 0.02, mx + 0.02, d / 2 - 0.16, h + 0.14, "metal"),
        _box(mx - sw / 2, d / 2 - 0.16, h + 0.1, mx + sw / 2, d / 2 - 0.13, h + 0.1 + sw * 0.6, "screen"),
        _box(mx - 0.22, -d / 2 + 0.1, h, mx + 0.22, -d / 2 + 0.26, h + 0.025, "metal"),
    ]
    return parts


def sofa(rng, w: float, seats: int) -> list[Part]:
    """Base on the floor, seat cushions, a back and two arms."""
    d, seat_h, arm = _u(rng, 0.85, 0.95), _u(rng, 0.42, 0.46), _u(rng, 0.15, 0.22)
    back_t, back_h = _u(rng, 0.18, 0.24), _u(rng, 0.78, 0.88)
    parts = [
        _box(-w / 2, -d / 2, 0.0, w / 2, d / 2, seat_h - 0.12, "frame"),
        _box(-w / 2, d / 2 - back_t, seat_h - 0.12, w / 2, d / 2, back_h, "fabric"),
        _box(-w / 2, -d / 2, seat_h - 0.12, -w / 2 + arm, d / 2 - back_t, seat_h + 0.18, "fabric"),
        _box(w / 2 - arm, -d / 2, seat_h - 0.12, w / 2, d / 2 - back_t, seat_h + 0.18, "fabric"),
    ]
    inner = (w - 2 * arm) / seats
    for k in range(seats):
        x0 = -w / 2 + arm + k * inner
        parts.append(_box(x0, -d / 2, seat_h - 0.12, x0 + inner, d / 2 - back_t, seat_h, "cushion"))
    return parts


def bed(rng) -> list[Part]:
    """Frame, mattress, headboard at the back, one or two pillows, a blanket."""
    w, length = (_u(rng, 1.4, 1.6), _u(rng, 1.95, 2.05)) if rng.uniform() < 0.7 else (0.9, _u(rng, 1.9, 2.0))
    frame_h, matt = _u(rng, 0.28, 0.34), _u(rng, 0.18, 0.24)
    d = length + 0.06
    top = frame_h + matt
    parts = [
        _box(-w / 2, -d / 2, 0.0, w / 2, d / 2 - 0.06, frame_h, "frame"),
        _box(-w / 2 - 0.03, d / 2 - 0.06, 0.0, w / 2 + 0.03, d / 2, _u(rng, 0.9, 1.1), "wood"),
        _box(-w / 2 + 0.02, -d / 2 + 0.02, frame_h, w / 2 - 0.02, d / 2 - 0.06, top, "fabric"),
        _box(-w / 2 + 0.01, -d / 2 + 0.01, top - 0.06, w / 2 - 0.01, d / 2 - 0.65, top + 0.03, "cushion"),
    ]
    n = 2 if w > 1.2 else 1
    pw = (w - 0.2) / n
    for k in range(n):
        x0 = -w / 2 + 0.1 + k * pw
        parts.append(_box(x0 + 0.02, d / 2 - 0.55, top, x0 + pw - 0.02, d / 2 - 0.15, top + 0.12, "paint"))
    return parts


def shelf(rng, w: float, h: float) -> list[Part]:
    """An open bookcase: sides, top, plinth, back, boards, and rows of books of random sizes."""
    d, t = _u(rng, 0.3, 0.4), 0.02
    boards = int(rng.integers(3, 5))
    parts = [
        _box(-w / 2, -d / 2, 0.0, -w / 2 + t, d / 2, h, "wood"),
        _box(w / 2 - t, -d / 2, 0.0, w / 2, d / 2, h, "wood"),
        _box(-w / 2 + t, -d / 2, h - t, w / 2 - t, d / 2, h, "wood"),
        _box(-w / 2 + t, -d / 2, 0.0, w / 2 - t, d / 2, 0.08, "wood"),
        _box(-w / 2 + t, d / 2 - 0.01, 0.08, w / 2 - t, d / 2, h - t, "paint"),
    ]
    gap = (h - 0.08 - t) / boards
    for k in range(boards):
        z = 0.08 + k * gap
        if k > 0:
            parts.append(_box(-w / 2 + t, -d / 2, z - t, w / 2 - t, d / 2 - 0.01, z, "wood"))
        x = -w / 2 + t + (_u(rng, 0.02, 0.1) if rng.uniform() < 0.7 else 0.0)  # books touch or leave >= 2 cm
        while True:
            bw = _u(rng, 0.03, 0.08)
            if x + bw > w / 2 - t - 0.02 or rng.uniform() < 0.06:
                break
            bh, bd = _u(rng, 0.55, 0.85) * (gap - t), _u(rng, 0.6, 0.9) * (d - 0.01)
            role = f"book{int(rng.integers(0, 4))}"
            parts.append(_box(x, d / 2 - 0.01 - bd, z, x + bw, d / 2 - 0.01, z + bh, role))
            x += bw + (_u(rng, 0.05, 0.2) if rng.uniform() < 0.1 else 0.0)
    return parts


def cabinet(rng, w: float, d: float, h: float, doors: int) -> list[Part]:
    """A body on a recessed plinth with door fronts and thin handles."""
    parts = [
        _box(-w / 2 + 0.03, -d / 2 + 0.03, 0.0, w / 2 - 0.03, d / 2, 0.08, "metal"),
        _box(-w / 2, -d / 2 + 0.02, 0.08, w / 2, d / 2, h, "paint"),
    ]
    dw = w / doors
    for k in range(doors):
        x0 = -w / 2 + k * dw
        parts.append(_box(x0 + 0.005, -d / 2, 0.09, x0 + dw - 0.005, -d / 2 + 0.02, h - 0.01, "wood"))
        hx = x0 + dw - 0.06 if k % 2 == 0 else x0 + 0.04
        parts.append(_box(hx, -d / 2 - 0.02, h - 0.35, hx + 0.02, -d / 2, h - 0.15, "metal"))
    return parts


def counter(rng, w: float) -> list[Part]:
    """Kitchen counter: cabinets, an overhanging worktop and wall cabinets above (back at +y)."""
    d, h = 0.6, _u(rng, 0.88, 0.92)
    parts = cabinet(rng, w, d - 0.02, h - 0.04, max(2, int(w / 0.6)))
    parts = [((lo[0], lo[1] + 0.01, lo[2]), (hi[0], hi[1] + 0.01, hi[2]), r) for lo, hi, r in parts]  # back flush at +d/2
    parts.append(_box(-w / 2, -d / 2 - 0.02, h - 0.04, w / 2, d / 2, h, "stone"))
    upper = _u(rng, 1.45, 1.55)
    parts.append(_box(-w / 2, d / 2 - 0.35, upper, w / 2, d / 2, upper + 0.7, "paint"))
    return parts


def floor_lamp(rng) -> list[Part]:
    """Base plate, a 2.5-3 cm pole, a shade."""
    h, pole, r = _u(rng, 1.5, 1.75), _u(rng, 0.025, 0.03), _u(rng, 0.18, 0.24)
    return [
        _box(-0.14, -0.14, 0.0, 0.14, 0.14, 0.03, "metal"),
        _box(-pole / 2, -pole / 2, 0.03, pole / 2, pole / 2, h - 0.25, "metal"),
        _box(-r, -r, h - 0.3, r, r, h, "shade"),
    ]


def table_lamp(rng, x: float, y: float, z: float) -> list[Part]:
    """A small lamp standing at (x, y, z): base, 2 cm pole, shade."""
    h, r = _u(rng, 0.35, 0.45), _u(rng, 0.1, 0.13)
    return [
        _box(x - 0.07, y - 0.07, z, x + 0.07, y + 0.07, z + 0.03, "metal"),
        _box(x - 0.01, y - 0.01, z + 0.03, x + 0.01, y + 0.01, z + h - 0.15, "metal"),
        _box(x - r, y - r, z + h - 0.18, x + r, y + r, z + h, "shade"),
    ]


def plant(rng) -> list[Part]:
    """Pot, a 3 cm stem and crossing foliage blocks (heights on a 6 cm grid: blocks overlap, touch or are >= 6 cm apart)."""
    p, ph = _u(rng, 0.14, 0.2), _u(rng, 0.3, 0.45)
    base, step, levels = ph + 0.2, 0.06, int(rng.integers(6, 15))
    top = _mm(base + step * levels)
    parts = [_box(-p, -p, 0.0, p, p, ph, "pot"), _box(-p + 0.02, -p + 0.02, ph, p - 0.02, p - 0.02, ph + 0.02, "soil")]
    parts.append(_box(-0.015, -0.015, ph + 0.02, 0.015, 0.015, top + 0.02, "stem"))
    for k in range(int(rng.integers(2, 4))):
        r, z = _u(rng, 0.12, 0.25), _mm(base + step * int(rng.integers(0, levels - 2)))
        long = r + 0.1
        parts.append(
            _box(-long, -r * 0.6, z, long, r * 0.6, z + 0.18, "leaf")
            if k % 2 == 0
            else _box(-r * 0.6, -long, z, r * 0.6, long, z + 0.18, "leaf")
        )
    span = max(max(abs(a[0]), abs(b[0]), abs(a[1]), abs(b[1])) for a, b, _ in parts)
    parts.append(_box(-0.5 * span, -0.5 * span, top, 0.5 * span, 0.5 * span, top + 0.18, "leaf"))
    return parts


def box_stack(rng) -> list[Part]:
    """One to three cardboard boxes stacked, each smaller and a little shifted sideways."""
    parts, z = [], 0.0
    w, d = _u(rng, 0.35, 0.6), _u(rng, 0.3, 0.5)
    back = d / 2
    for k in range(int(rng.integers(1, 4))):  # backs aligned (the stack stands against a wall)
        h = _u(rng, 0.2, 0.4)
        dx = _u(rng, -0.04, 0.04) if k else 0.0
        parts.append(_box(-w / 2 + dx, back - d, z, w / 2 + dx, back, z + h, f"box{k % 2}"))
        z += h
        w, d = _mm(w * _u(rng, 0.75, 0.95)), _mm(d * _u(rng, 0.75, 0.95))
    return parts


def tv_stand(rng, w: float) -> list[Part]:
    """A low cabinet with a television (thin neck) on it."""
    h = _u(rng, 0.45, 0.55)
    parts = cabinet(rng, w, 0.42, h, 2)
    sw = _mm(min(w - 0.2, _u(rng, 1.0, 1.3)))
    parts += [
        _box(-0.15, -0.08, h, 0.15, 0.12, h + 0.02, "metal"),
        _box(-0.02, 0.0, h + 0.02, 0.02, 0.04, h + 0.1, "metal"),
        _box(-sw / 2, 0.04, h + 0.06, sw / 2, 0.09, h + 0.06 + sw * 0.57, "screen"),
    ]
    return parts


def painting(rng, w: float, h: float) -> list[Part]:
    """A framed picture, 3 cm deep, hung with its back at +y (z from 0 to h, raised by the caller)."""
    return [
        _box(-w / 2, -0.015, 0.0, w / 2, 0.015, h, "frame"),
        _box(-w / 2 + 0.04, -0.025, 0.04, w / 2 - 0.04, 0.0, h - 0.04, "canvas"),
    ]
