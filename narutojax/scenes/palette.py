"""Materials of the procedural scenes: a pattern, two colours, a period and a grain, per role.

A material is ``(pattern, color_a, color_b, scale, grain, cell)``: pattern one of
``boxmesh.PATTERN_*`` (checker, vertical stripes, horizontal stripes, smooth noise) blending
color_a -> color_b with period ``scale`` metres, ``grain`` the amplitude of the fine per-vertex
brightness noise, ``cell`` the mesh grid size in metres of surfaces made of it. Colours are drawn
from a numpy Generator, so every object gets its own shades.
"""

from __future__ import annotations

import colorsys

import numpy as np

from narutojax.scenes.boxmesh import PATTERN_CHECKER, PATTERN_HSTRIPES, PATTERN_NOISE, PATTERN_VSTRIPES

SHELL_CELL = 0.1  # mesh grid of floors, walls and ceilings, metres
FURNITURE_CELL = 0.05  # mesh grid of furniture, metres

Material = tuple[int, tuple[float, float, float], tuple[float, float, float], float, float, float]


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1)))
    return (round(r, 4), round(g, 4), round(b, 4))


def _pair(rng, hue, sat, val, dv, dh=0.0, pattern=PATTERN_NOISE, scale=0.15, grain=0.1, cell=FURNITURE_CELL):
    """A material whose two colours differ by dv in value and dh in hue."""
    h = hue + rng.uniform(-0.03, 0.03)
    s = sat + rng.uniform(-0.08, 0.08)
    v = val + rng.uniform(-0.08, 0.08)
    return (pattern, _hsv(h, s, v), _hsv(h + dh, s, v - dv), float(scale), float(grain), float(cell))


def material(rng: np.random.Generator, role: str) -> Material:
    """A fresh material for a part role (furniture roles and shell roles); unknown roles get a random paint."""
    if role == "wood":
        return _pair(rng, 0.08, 0.55, 0.62, 0.22, pattern=PATTERN_HSTRIPES if rng.uniform() < 0.3 else PATTERN_NOISE, scale=0.08)
    if role in ("leg", "frame"):
        return _pair(rng, rng.choice([0.07, 0.6]), 0.3, 0.3, 0.12, scale=0.1)
    if role in ("fabric", "cushion"):
        return _pair(rng, rng.uniform(), rng.uniform(0.3, 0.7), rng.uniform(0.45, 0.8), 0.25, dh=0.05, scale=0.1, grain=0.15)
    if role == "metal":
        return _pair(rng, 0.6, 0.05, 0.6, 0.15, scale=0.1, grain=0.06)
    if role == "screen":
        return _pair(rng, 0.62, 0.5, 0.2, 0.12, pattern=PATTERN_HSTRIPES, scale=0.03, grain=0.2)
    if role == "shade":
        return _pair(rng, 0.12, 0.25, 0.95, 0.15, scale=0.05)
    if role == "pot":
        return _pair(rng, 0.04, 0.65, 0.65, 0.2, pattern=PATTERN_HSTRIPES, scale=0.05)
    if role == "soil":
        return _pair(rng, 0.07, 0.6, 0.25, 0.1, scale=0.04, grain=0.2)
    if role in ("stem", "leaf"):
        return _pair(rng, 0.3, 0.7, 0.55 if role == "leaf" else 0.35, 0.3, dh=0.06, scale=0.06, grain=0.2)
    if role.startswith("book"):
        return _pair(rng, rng.uniform(), 0.7, 0.7, 0.1, pattern=PATTERN_HSTRIPES, scale=0.04, grain=0.05)
    if role.startswith("box"):
        return _pair(rng, 0.09, 0.5, 0.7, 0.15, scale=0.2, grain=0.12)
    if role == "stone":
        return _pair(rng, rng.uniform(), 0.1, 0.75, 0.3, scale=0.05, grain=0.15)
    if role == "canvas":
        hue = rng.uniform()
        return _pair(rng, hue, 0.8, 0.8, 0.35, dh=0.35, scale=0.12, grain=0.1)
    if role == "floor_wood":
        return _pair(rng, 0.08, 0.55, 0.6, 0.18, pattern=PATTERN_CHECKER, scale=0.3, grain=0.12, cell=SHELL_CELL)
    if role == "floor_tile":
        return _pair(rng, rng.uniform(), 0.15, 0.8, 0.35, pattern=PATTERN_CHECKER, scale=0.4, grain=0.06, cell=SHELL_CELL)
    if role == "carpet":
        return _pair(rng, rng.uniform(), 0.4, 0.55, 0.2, pattern=PATTERN_CHECKER, scale=0.5, grain=0.15, cell=SHELL_CELL)
    if role == "wall":
        return _pair(
            rng,
            rng.uniform(),
            0.2,
            0.85,
            0.12,
            pattern=PATTERN_VSTRIPES,
            scale=float(rng.choice([0.2, 0.3])),
            grain=0.06,
            cell=SHELL_CELL,
        )
    if role == "ceiling":
        return _pair(rng, 0.1, 0.05, 0.93, 0.12, scale=0.6, grain=0.05, cell=SHELL_CELL)
    if role == "light":
        return _pair(rng, 0.14, 0.1, 0.99, 0.05, pattern=PATTERN_VSTRIPES, scale=0.1, grain=0.02)
    return _pair(
        rng, rng.uniform(), 0.35, 0.75, 0.18, pattern=PATTERN_VSTRIPES if role == "paint2" else PATTERN_NOISE, scale=0.12
    )
