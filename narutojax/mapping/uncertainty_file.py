"""``uncertainty.npz``: sigma^2 at the uncertainty grid's vertices, written into every run folder.

Keys (SPEC section 8): ``sigma2`` (nx, ny, nz) float32, ``origin`` (3,), ``voxel`` (), ``initial_sigma2`` ()
(the value every vertex starts at); vertex (i, j, k) sits at origin + (i, j, k) * voxel. For the
Uncertainty Net ablation the net is evaluated at the same vertices.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

KEYS = ("sigma2", "origin", "voxel", "initial_sigma2")


def vertex_positions(spec) -> np.ndarray:
    """World positions of the grid vertices. spec: ``UncertaintyGridSpec`` -> (nx, ny, nz, 3) float32."""
    axes = [spec.origin[a] + np.arange(spec.shape[a]) * spec.voxel for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).astype(np.float32)


def vertex_sigma2(field, params) -> np.ndarray:
    """sigma^2 at every grid vertex. field: ``Field``, params: ``FieldParams`` -> (nx, ny, nz) float32."""
    spec = field.grid_spec
    if field.uses_grid:
        return np.asarray(jax.nn.softplus(params.uncertainty) + field.cfg.uncertainty_min, np.float32)
    points = jnp.asarray(vertex_positions(spec).reshape(-1, 3))
    sigma2 = jax.jit(field.uncertainty_batch)(params, points)
    return np.asarray(sigma2, np.float32).reshape(spec.shape)


def initial_sigma2(cfg) -> float:
    """sigma^2 every vertex starts at: softplus(uncertainty_init) + uncertainty_min."""
    return float(jax.nn.softplus(jnp.float32(cfg.uncertainty_init)) + jnp.float32(cfg.uncertainty_min))


def save(path, field, params) -> None:
    """Write ``uncertainty.npz`` for the field's current parameters."""
    spec = field.grid_spec
    np.savez(
        Path(path),
        sigma2=vertex_sigma2(field, params),
        origin=np.asarray(spec.origin, np.float32),
        voxel=np.float32(spec.voxel),
        initial_sigma2=np.float32(initial_sigma2(field.cfg)),
    )


def load(path) -> dict:
    """Read an ``uncertainty.npz``; a clear error names the file and a missing key. -> dict of arrays."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"uncertainty file {path} does not exist")
    with np.load(path) as data:
        missing = [k for k in KEYS if k not in data.files]
        if missing:
            raise ValueError(f"uncertainty file {path} lacks key(s) {', '.join(missing)}; expected {', '.join(KEYS)}")
        return {k: np.asarray(data[k]) for k in KEYS}
