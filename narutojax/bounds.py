"""The one bound validator: [[xmin, xmax], [ymin, ymax], [zmin, zmax]] in metres (SPEC section 3),
and the one lattice size rule over a bound.

Scenes, the mapper's grids and the planner's volumes all take their bound through ``check_bound``;
a bad one gets one message that names where it came from and what is wrong. The planner's volumes
and the mesh lattice both size their lattices with ``lattice_shape``.
"""

from __future__ import annotations

import math

import numpy as np


def check_bound(bound, where: str = "bound", error: type = ValueError) -> np.ndarray:
    """Validate a bound: concrete (not traced), shape (3, 2), finite, min < max on each axis.

    where: names the bound in the message; error: the exception type to raise. -> float64 (3, 2).
    """
    try:
        arr = np.asarray(bound, dtype=np.float64)
    except Exception as err:  # a jax tracer, a ragged list, strings: all the same mistake
        raise error(f"{where}: bound must be a concrete [[xmin,xmax],[ymin,ymax],[zmin,zmax]] array, not {type(bound).__name__}") from err
    if arr.shape != (3, 2):
        raise error(f"{where}: bound must be [[xmin,xmax],[ymin,ymax],[zmin,zmax]], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{where}: bound has non-finite values {arr.tolist()}")
    if np.any(arr[:, 1] <= arr[:, 0]):
        raise error(f"{where}: bound is empty (min >= max on some axis): {arr.tolist()}")
    return arr


def lattice_shape(bound, voxel: float, where: str = "lattice") -> tuple[int, int, int]:
    """Lattice points per axis for ``voxel`` spacing from the bound's minimum corner, not past its
    maximum (1e-3 voxel of slack for float rounding). bound: (3, 2) -> (X, Y, Z)."""
    if not (isinstance(voxel, (int, float, np.floating)) and voxel > 0 and math.isfinite(voxel)):
        raise ValueError(f"{where}: voxel must be a positive number, got {voxel!r}")
    arr = check_bound(bound, where)
    return tuple(int(math.floor((hi - lo) / voxel + 1e-3)) + 1 for lo, hi in arr)
